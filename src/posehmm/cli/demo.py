"""``posehmm demo``: HHMM-M against a plain HMM on the embedded synthetic walking data (no files needed)."""

from __future__ import annotations

from ._options import POLICY, add_force, add_quiet, check_output, int_between, seed_type


def register(sub) -> None:
    p = sub.add_parser("demo", help="fit HHMM-M and a plain HMM on embedded synthetic walking; animate samples",
                       description="Fit HHMM-M (Algorithm 1) and a plain Gaussian HMM on synthetic CMU-like "
                                   "walking of three subjects, print their held-out per-frame log-likelihoods "
                                   "on a fourth subject side by side, and write an animation of motion "
                                   "sampled from the HHMM. " + POLICY)
    p.add_argument("--states", type=int_between(2, 100), default=6, help="number of hidden states Q, 2 to 100 (default 6)")
    p.add_argument("--seed", type=seed_type, default=0, help="random seed, 0 to 2**63 - 1 (default 0)")
    p.add_argument("--frames", type=int_between(2, 10_000), default=60,
                   help="frames per sampled sequence, 2 to 10000 (default 60)")
    p.add_argument("--out", default="posehmm-demo.gif", help="animation file (.gif, .mp4 or .png; default "
                                                             "posehmm-demo.gif)")
    p.add_argument("--paper", action="store_true",
                   help="fit both models exactly as the paper states them (frame-wise, no per-sequence transform) "
                        "instead of the settings 'posehmm fit' uses by default (see 'posehmm fit --help')")
    p.add_argument("--no-animation", action="store_true", help="skip the animation")
    p.add_argument("--view", metavar="PAGE.html", default=None,
                   help="also write an interactive viewer (posehmm view) of three HHMM samples beside a held-out "
                        "clip; open it in any browser")
    p.add_argument("--open", action="store_true", help="with --view: open the viewer in the default web browser")
    add_quiet(p)
    add_force(p)
    p.set_defaults(func=run, x64=True)


def run(args) -> int:
    if args.open and args.view is None:
        from ..errors import InvalidValueError

        raise InvalidValueError("--open: only with --view PAGE.html")
    if not args.no_animation:
        from ..viz.animate import FORMATS

        check_output("--out", args.out, suffixes=FORMATS, force=args.force)
    if args.view is not None:
        check_output("--view", args.view, suffixes=(".html", ".htm"), force=args.force,
                     inputs=[] if args.no_animation else [args.out])
    import jax
    import numpy as np

    from ..data.preprocess import Pipeline
    from ..datasets import demo_dataset
    from .. import registry
    from ..models import HHMM, GaussianHMM

    motions = demo_dataset(subjects=(1, 2, 3, 4), trials=2, seed=args.seed)
    held_out = [m.meta.get("subject") == 4 for m in motions]
    train = [m for m, h in zip(motions, held_out) if not h]
    test = [m for m, h in zip(motions, held_out) if h]
    pipeline = Pipeline.fit(train)
    xs_train, xs_test = pipeline.transform_many(train), pipeline.transform_many(test)
    print(f"posehmm demo: synthetic walking, {len(xs_train)} training clips (subjects 1-3), {len(xs_test)} held-out "
          f"(subject 4); {pipeline.dim} channels at {pipeline.frame_rate:g} fps, Q={args.states}, seed={args.seed}")
    def options(kind: str) -> dict:
        return {} if args.paper else registry.info(kind).recommended

    hhmm = HHMM(num_states=args.states, seed=args.seed, **options("hhmm-m")).fit(xs_train, progress=not args.quiet)
    hmm = GaussianHMM(num_states=args.states, seed=args.seed, **options("hmm")).fit(xs_train, progress=not args.quiet)
    if not args.paper:
        print("settings: " + ", ".join(f"{k}={v}" for k, v in options("hhmm-m").items())
              + " (--paper: the paper's frame-wise model)")
    rows = [("HHMM-M (theta adapted)", hhmm, hhmm.score(xs_train), hhmm.score(xs_test)),
            ("HHMM-M (prior mean)", hhmm, hhmm.score(xs_train, adapt=False), hhmm.score(xs_test, adapt=False)),
            ("plain HMM", hmm, hmm.score(xs_train), hmm.score(xs_test))]
    print(f"{'model':24s} {'iters':>5s} {'seconds':>8s} {'train LL/frame':>15s} {'held-out LL/frame':>18s}")
    for name, model, tr, te in rows:
        print(f"{name:24s} {model.info.num_iterations:5d} {model.info.seconds:8.2f} "
              f"{tr.per_frame_log_likelihood:15.3f} {te.per_frame_log_likelihood:18.3f}")
    if not args.no_animation:
        from ..viz.animate import animate_motions

        samples = hhmm.sample(jax.random.PRNGKey(args.seed), 2, args.frames)
        sk = train[0].skeleton
        gen = [pipeline.inverse(np.asarray(x), skeleton=sk, source=f"HHMM sample {i}") for i, x in enumerate(samples.x)]
        out = animate_motions(gen, args.out, fps=pipeline.frame_rate, titles=[m.source for m in gen])
        print(f"animation of {len(gen)} sampled sequences: {out}")
    if args.view is not None:
        from ..viz.viewer import motion_panel, write_viewer

        sk = train[0].skeleton
        samples = hhmm.sample(jax.random.PRNGKey(args.seed + 1), 3, args.frames)
        panels = [motion_panel(pipeline.inverse(np.asarray(x), skeleton=sk, source=f"sample {i + 1}"),
                               f"HHMM-M sample {i + 1}") for i, x in enumerate(samples.x)]
        panels.append(motion_panel(test[0], "held-out synthetic clip (subject 4)"))
        page = write_viewer(panels, args.view, title="posehmm demo: HHMM-M samples and a held-out clip")
        print(f"viewer of {len(panels) - 1} samples and a held-out clip: {page} (open it in a browser)")
        if args.open:
            import webbrowser

            from .._files import commit_outputs

            commit_outputs()
            webbrowser.open(page.resolve().as_uri())
    return 0
