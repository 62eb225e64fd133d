"""``posehmm evaluate reconstruction|likelihood|synthesis``: score a model file on mocap files."""

from __future__ import annotations

from pathlib import Path

from ._options import POLICY, add_force, add_json, add_quiet, check_json_output, int_between, seed_type

PARTS = ("left_leg", "right_leg", "left_arm", "right_arm", "torso", "head")


def register(sub) -> None:
    ev = sub.add_parser("evaluate", help="score a fitted model on mocap files (reconstruction, likelihood, synthesis)",
                        description="Evaluate a model file on raw mocap files with the paper's protocols; the "
                                    "model's stored preprocessing pipeline maps the files to model space. " + POLICY)
    evs = ev.add_subparsers(dest="evaluation", metavar="EVALUATION", required=True, parser_class=sub._parser_class)

    def common(p, files_required=True):
        p.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
        if files_required:
            p.add_argument("files", nargs="+", metavar="FILES", help="test motion files (.amc, .bvh, exp-map .txt)")
        p.add_argument("--asf", help="ASF skeleton for AMC files (default: NN.asf beside each file)")
        add_json(p, "the results (default: a text summary)")
        add_quiet(p)
        add_force(p)

    r = evs.add_parser("reconstruction", help="hide a body part, impute it, score PCC and MSE", description=POLICY)
    common(r)
    r.add_argument("--hide", required=True, choices=PARTS, help="body part whose channels are hidden")
    r.add_argument("--hide-frames", "--frames", dest="hide_frames", default="first-half", choices=("first-half", "all"),
                   help="which frames of each test window are hidden (default first-half; --frames is an old "
                        "spelling)")
    r.add_argument("--plot", metavar="OUT", help="also draw true vs imputed traces of the hidden channels, the "
                                                "hidden span shaded and the imputation's ±2 std posterior band "
                                                "(HMM-family models), for the first test sequences (.png/.pdf/.svg)")
    r.add_argument("--animate", metavar="OUT", help="also animate the first test sequence: truth beside the "
                                                   "reconstruction, the imputed part in orange (.gif/.mp4/.png)")
    r.set_defaults(func=run_reconstruction, x64=True)

    lk = evs.add_parser("likelihood", help="per-frame held-out log-likelihood", description=POLICY)
    common(lk)
    lk.set_defaults(func=run_likelihood, x64=True)

    sy = evs.add_parser("synthesis", help="generate motion and score its diversity (average largest SSIM, MMD)",
                        description=POLICY)
    common(sy, files_required=False)
    sy.add_argument("--num", type=int_between(2, 1000), default=100,
                    help="number of generated sequences, 2 to 1000: SSIM compares every pair (default 100)")
    sy.add_argument("--frames", type=int_between(7, 10_000), default=None,
                    help="frames per generated sequence, 7 (for SSIM) to 10000 (default: the pipeline's window, "
                         "else 60)")
    sy.add_argument("--reference", nargs="+", metavar="FILES", help="reference (training) motion files")
    sy.add_argument("--seed", type=seed_type, default=0, help="random seed, 0 to 2**63 - 1 (default 0)")
    sy.set_defaults(func=run_synthesis, x64=True)


def _inputs(args) -> list:
    return [*getattr(args, "files", []), *(getattr(args, "reference", None) or []), args.model, args.asf]


def run_reconstruction(args) -> int:
    from ..errors import InvalidValueError
    from ..data.io import skeleton_from_record
    from ..experiments.protocol import evaluate_reconstruction, reconstruct_hidden
    from ..viz.animate import FORMATS
    from ..viz.reconstruction import FIGURE_FORMATS
    from ._common import Stages, load_model, model_sequences, report
    from ._options import check_output

    check_json_output(args, _inputs(args))
    for flag, path, suffixes in (("--plot", args.plot, FIGURE_FORMATS), ("--animate", args.animate, FORMATS)):
        if path is not None:
            check_output(flag, path, suffixes=suffixes, inputs=_inputs(args) + [args.json], force=args.force)
    if args.plot is not None and args.animate is not None and Path(args.plot).resolve() == Path(args.animate).resolve():
        raise InvalidValueError(f"--plot and --animate name the same file {args.plot}")
    steps = ["load model", "read files", "reconstruct"] + (["draw"] if args.plot or args.animate else [])
    with Stages("evaluate reconstruction", steps, args.quiet) as stages:
        stages.step("load model")
        model, pipeline = load_model(args.model)
        if args.animate and skeleton_from_record((model.data_info or {}).get("skeleton")) is None:
            raise InvalidValueError(f"--animate needs the training skeleton, which {args.model} does not store")
        groups = pipeline.channel_groups()
        idx = groups.get(args.hide, [])
        if not idx:
            raise InvalidValueError(f"cannot hide {args.hide}: the model's skeleton has no {args.hide} channels "
                                    f"(parts with channels: {', '.join(k for k, v in groups.items() if v)})")
        stages.step("read files")
        _, seqs = model_sequences(args.files, args.asf, pipeline)
        stages.step("reconstruct")
        res = evaluate_reconstruction(model, seqs, idx, frames=args.hide_frames, emission_dim=model.emission_dim,
                                      degrees_per_unit=pipeline.degrees_per_unit())
        if args.plot or args.animate:
            stages.step("draw")
            triplets = reconstruct_hidden(model, seqs[:4], idx, frames=args.hide_frames)
            _draw(args, model, pipeline, triplets, idx)
    res.update({"model": args.model, "files": list(args.files), "hide": args.hide, "frames": args.hide_frames,
                "hidden_channels": [pipeline.feature_names[i] for i in idx]})
    report(args.json, res, f"reconstruction of {args.hide}: PCC {res['pcc']:.4f} ± {res['pcc_std']:.4f}, "
                           f"MSE {res['mse']:.4f} ± {res['mse_std']:.4f}, RMSE {res['rmse_deg']:.2f} deg over "
                           f"{len(seqs)} sequences")
    return 0


def _draw(args, model, pipeline, triplets, idx) -> None:
    import numpy as np

    from ..data.io import skeleton_from_record
    from ..viz.reconstruction import plot_reconstruction

    if args.plot:
        stds = None
        if callable(getattr(model, "reconstruct_std", None)):      # the HMM family: the posterior band
            stds = [model.reconstruct_std(np.where(h, 0.0, t), ~h) for t, _, h in triplets]
        plot_reconstruction(triplets, args.plot, stds=stds, channel_names=pipeline.feature_names,
                            frame_rate=pipeline.frame_rate, titles=[f"window {i}" for i in range(len(triplets))])
    if args.animate:
        from ..errors import InvalidValueError
        from ..viz.reconstruction import animate_reconstruction

        skeleton = skeleton_from_record((model.data_info or {}).get("skeleton"))
        if skeleton is None:
            raise InvalidValueError(f"--animate needs the training skeleton, which {args.model} does not store")
        true, pred, _ = triplets[0]
        animate_reconstruction(pipeline, true, pred, idx, skeleton, args.animate, part=args.hide,
                               progress=not args.quiet)


def run_likelihood(args) -> int:
    from ..experiments.protocol import evaluate_likelihood
    from ._common import Stages, load_model, model_sequences, report

    check_json_output(args, _inputs(args))
    with Stages("evaluate likelihood", ["load model", "read files", "score"], args.quiet) as stages:
        stages.step("load model")
        model, pipeline = load_model(args.model)
        stages.step("read files")
        _, seqs = model_sequences(args.files, args.asf, pipeline)
        stages.step("score")
        res = evaluate_likelihood(model, seqs, emission_dim=model.emission_dim)
    res.update({"model": args.model, "files": list(args.files)})
    report(args.json, res, f"per-frame log-likelihood {res['per_frame_log_likelihood']:.4f} over {len(seqs)} sequences")
    return 0


def run_synthesis(args) -> int:
    from ..errors import InvalidValueError
    from ..experiments.protocol import evaluate_synthesis
    from ._common import Stages, load_model, model_sequences, report

    check_json_output(args, _inputs(args))
    with Stages("evaluate synthesis", ["load model", "read files", "generate and score"], args.quiet) as stages:
        stages.step("load model")
        model, pipeline = load_model(args.model)
        frames = args.frames or pipeline.config.window or 60
        if frames < 7:
            raise InvalidValueError(f"--frames must be >= 7 for SSIM, got {frames}")
        stages.step("read files")
        ref = model_sequences(args.reference, args.asf, pipeline)[1] if args.reference else None
        stages.step("generate and score")
        res, _ = evaluate_synthesis(model, args.num, frames, ref, seed=args.seed)
    res.update({"model": args.model, "num": args.num, "frames": frames, "seed": args.seed,
                "reference": list(args.reference or [])})
    report(args.json, res, f"average largest SSIM vs generated {res['ssim_vs_generated']:.4f}"
                           + (f", vs reference {res['ssim_vs_reference']:.4f}, training {res['ssim_training']:.4f}"
                              if ref is not None else ""))
    return 0
