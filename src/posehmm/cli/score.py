"""``posehmm score``: per-frame held-out log-likelihood of mocap files under a model file."""

from __future__ import annotations

from ._options import POLICY, add_force, add_json, add_quiet, check_json_output, int_between, seed_type

MAX_MC = 1000
"""Most Monte Carlo draws of ``--mc`` (the draws for every sequence are held at once: S x N parameter sets)."""


def register(sub) -> None:
    s = sub.add_parser("score", help="per-frame held-out log-likelihood of mocap files under a model",
                       description="Preprocess FILES with the model's stored pipeline and report the per-frame "
                                   "log-likelihood (HHMM: theta MAP-adapted to each sequence by default). " + POLICY)
    s.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
    s.add_argument("files", nargs="+", metavar="FILES", help="motion files or 'demo'")
    s.add_argument("--asf", help="ASF skeleton for AMC files")
    s.add_argument("--no-adapt", action="store_true", help="HHMM: score at the prior mean instead of adapting")
    s.add_argument("--mc", type=int_between(0, MAX_MC), default=0, metavar="S",
                   help=f"HHMM: Monte Carlo estimate over S draws theta ~ prior, S <= {MAX_MC} (uses --seed)")
    s.add_argument("--seed", type=seed_type, default=0, help="seed of the Monte Carlo draws, 0 to 2**63 - 1 (default 0)")
    add_json(s, "the scores (default: a text summary)")
    add_quiet(s)
    add_force(s)
    s.set_defaults(func=run_score, x64=True)


def run_score(args) -> int:
    from .. import registry
    from ..errors import InvalidValueError
    from ._common import DEMO, Stages, model_sequences, pipeline_of, report

    check_json_output(args, [f for f in args.files if f != DEMO] + [args.model, args.asf])
    import jax

    from ..models.io import load

    with Stages("score", ["load model", "read files", "score"], quiet=args.quiet) as stages:
        stages.step("load model")
        model = load(args.model)
        if not model.has_likelihood:
            scorable = [k for k in registry.kinds() if registry.model_class(k).has_likelihood]
            raise InvalidValueError(f"{args.model}: a {model.kind} model has no likelihood to score; "
                                    f"score works on {', '.join(scorable)} models")
        if not model.hierarchical and (args.mc or args.no_adapt):
            flag = "--mc" if args.mc else "--no-adapt"
            hierarchical = [k for k in registry.kinds() if registry.model_class(k).hierarchical]
            raise InvalidValueError(f"{flag}: only for hierarchical models ({', '.join(hierarchical)}); {args.model} "
                                    f"is a {model.kind} model with one fixed set of parameters")
        pipeline = pipeline_of(model, args.model)
        stages.step("read files")
        sources, seqs = model_sequences(args.files, args.asf, pipeline)
        stages.step("score")
        score = model.score(seqs, adapt=not args.no_adapt, num_samples=args.mc,
                            key=jax.random.PRNGKey(args.seed) if args.mc else None)
    result = {"model": str(args.model), "kind": model.kind,
              "adapted": model.hierarchical and not args.no_adapt and not args.mc,
              "monte_carlo_samples": args.mc,
              "lower_bound": bool(getattr(model, "likelihood_is_bound", False)),
              "per_frame_log_likelihood": score.per_frame_log_likelihood,
              "per_sequence": [{"source": src, "frames": int(t), "log_likelihood": float(ll),
                                "per_frame_log_likelihood": float(pf)}
                               for src, t, ll, pf in zip(sources, score.num_frames, score.log_likelihood,
                                                         score.per_sequence)]}
    lines = [f"  {r['per_frame_log_likelihood']:12.6g}  {r['frames']:5d} frames  {r['source']}"
             for r in result["per_sequence"]]
    what = "lower bound on the per-frame log-likelihood" if result["lower_bound"] else "per-frame log-likelihood"
    report(args.json, result, f"{what} {score.per_frame_log_likelihood:.6g} over {len(seqs)} sequences", lines)
    return 0
