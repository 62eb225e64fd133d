"""``posehmm evaluate reconstruction|likelihood|synthesis`` and ``posehmm reproduce``."""

from __future__ import annotations

PARTS = ("left_leg", "right_leg", "left_arm", "right_arm", "torso", "head")


def register(sub) -> None:
    ev = sub.add_parser("evaluate", help="score a fitted model on mocap files (reconstruction, likelihood, synthesis)",
                        description="Evaluate a model file on raw mocap files with the paper's protocols; the "
                                    "model's stored preprocessing pipeline maps the files to model space.")
    evs = ev.add_subparsers(dest="evaluation", metavar="EVALUATION", required=True, parser_class=sub._parser_class)

    def common(p, files_required=True):
        p.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
        if files_required:
            p.add_argument("files", nargs="+", metavar="FILES", help="test motion files (.amc, .bvh, exp-map .txt)")
        p.add_argument("--asf", help="ASF skeleton for AMC files (default: NN.asf beside each file)")
        p.add_argument("--json", required=True, metavar="OUT", help="write the results as JSON to OUT ('-' = stdout)")

    r = evs.add_parser("reconstruction", help="hide a body part, impute it, score PCC and MSE")
    common(r)
    r.add_argument("--hide", required=True, choices=PARTS, help="body part whose channels are hidden")
    r.add_argument("--frames", default="first-half", choices=("first-half", "all"),
                   help="which frames of each test window are hidden (default first-half)")
    r.set_defaults(func=run_reconstruction)

    lk = evs.add_parser("likelihood", help="per-frame held-out log-likelihood")
    common(lk)
    lk.set_defaults(func=run_likelihood)

    sy = evs.add_parser("synthesis", help="generate motion and score its diversity (average largest SSIM, MMD)")
    common(sy, files_required=False)
    sy.add_argument("--num", type=int, default=100, help="number of generated sequences (default 100)")
    sy.add_argument("--frames", type=int, default=None,
                    help="frames per generated sequence (default: the pipeline's window, else 60)")
    sy.add_argument("--reference", nargs="+", metavar="FILES", help="reference (training) motion files")
    sy.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sy.set_defaults(func=run_synthesis)

    rp = sub.add_parser("reproduce", help="run the paper's experiments (Tables 1 and 3, Fig. 1) on a data directory",
                        description="Fit HMM, HHMM-M, HHMM-A (and baselines) for every action found in DIR, "
                                    "evaluate them and write tables (Markdown, CSV), figures, an animation per "
                                    "action and results.json.")
    rp.add_argument("--data-dir", required=True, metavar="DIR", help="motion-capture root (e.g. ../shared/data)")
    rp.add_argument("--out", required=True, metavar="RESULTS", help="output directory")
    rp.add_argument("--quick", action="store_true", help="one seed, Q in {5, 10}, few adversarial epochs (~minutes)")
    rp.add_argument("--actions", nargs="+", help="subset of actions (walking running boxing jumping_jacks)")
    rp.add_argument("--methods", nargs="+", help="methods (hmm hhmm-m hhmm-a crbm erd gpdm)")
    rp.add_argument("--states", nargs="+", type=int, help="Q values of the sweep (Fig. 1)")
    rp.add_argument("--table-states", type=int, help="Q used for the tables (default 10)")
    rp.add_argument("--seeds", nargs="+", type=int, help="seeds (default 0 1 2; --quick: 0)")
    rp.add_argument("--epochs", type=int, help="adversarial epochs per HHMM-A fit")
    rp.add_argument("--baseline-seeds", type=int, metavar="N",
                    help="run the baselines (crbm erd gpdm) on the first N seeds (default 1)")
    rp.add_argument("--baseline-option", action="append", default=[], metavar="METHOD.NAME=VALUE",
                    help="constructor argument of a baseline, e.g. erd.num_steps=500 (repeatable)")
    rp.add_argument("--no-animation", action="store_true", help="skip the GIFs of generated motion")
    rp.set_defaults(func=run_reproduce)


def _load(args):
    from ..data.preprocess import Pipeline
    from ..errors import ModelFileError
    from ..models.io import load

    model = load(args.model)
    if not model.preprocessing:
        raise ModelFileError(f"{args.model} stores no preprocessing pipeline; it cannot read raw mocap files")
    pipeline = Pipeline.from_dict(model.preprocessing, where=args.model)
    if pipeline.feature_dim != model.emission_dim:
        raise ModelFileError(f"{args.model}: its pipeline gives {pipeline.feature_dim} features but the model "
                             f"has emission_dim={model.emission_dim}")
    return model, pipeline


def _sequences(files, asf, pipeline):
    from ..data.io import read_motion
    from ..errors import InvalidValueError

    if not files:
        raise InvalidValueError("no input files given")
    seqs = []
    for f in files:
        motion = read_motion(f, asf=asf)
        seqs.extend(pipeline.transform_many([motion]))
    if not seqs:
        raise InvalidValueError(f"the files give no sequence of {pipeline.config.window} frames after preprocessing")
    return seqs


def _write_json(path: str, obj) -> None:
    import json
    import os
    import sys

    from ..data.io import atomic_write_text
    from ..errors import InvalidValueError
    from ..experiments.protocol import json_safe

    text = json.dumps(json_safe(obj), indent=1, allow_nan=False) + "\n"
    if path == "-":
        sys.stdout.write(text)
        return
    if os.path.isdir(path):
        raise InvalidValueError(f"--json {path} is a directory; give a file name")
    atomic_write_text(path, text)


def _init_jax():
    import jax

    jax.config.update("jax_enable_x64", True)


def run_reconstruction(args) -> int:
    _init_jax()
    from ..errors import InvalidValueError
    from ..experiments.protocol import evaluate_reconstruction

    model, pipeline = _load(args)
    groups = pipeline.channel_groups()
    idx = groups.get(args.hide, [])
    if not idx:
        raise InvalidValueError(f"cannot hide {args.hide}: the model's skeleton has no {args.hide} channels "
                                f"(parts with channels: {', '.join(k for k, v in groups.items() if v)})")
    seqs = _sequences(args.files, args.asf, pipeline)
    res = evaluate_reconstruction(model, seqs, idx, frames=args.frames, emission_dim=model.emission_dim)
    res.update({"model": args.model, "files": list(args.files), "hide": args.hide, "frames": args.frames,
                "hidden_channels": [pipeline.feature_names[i] for i in idx]})
    _write_json(args.json, res)
    if args.json != "-":
        print(f"reconstruction of {args.hide}: PCC {res['pcc']:.4f} ± {res['pcc_std']:.4f}, "
              f"MSE {res['mse']:.4f} ± {res['mse_std']:.4f} over {len(seqs)} sequences -> {args.json}")
    return 0


def run_likelihood(args) -> int:
    _init_jax()
    from ..experiments.protocol import evaluate_likelihood

    model, pipeline = _load(args)
    seqs = _sequences(args.files, args.asf, pipeline)
    res = evaluate_likelihood(model, seqs, emission_dim=model.emission_dim)
    res.update({"model": args.model, "files": list(args.files)})
    _write_json(args.json, res)
    if args.json != "-":
        print(f"per-frame log-likelihood {res['per_frame_log_likelihood']:.4f} over {len(seqs)} sequences -> {args.json}")
    return 0


def run_synthesis(args) -> int:
    _init_jax()
    from ..errors import InvalidValueError
    from ..experiments.protocol import evaluate_synthesis

    model, pipeline = _load(args)
    if args.num < 2:
        raise InvalidValueError(f"--num must be >= 2, got {args.num}")
    frames = args.frames or pipeline.config.window or 60
    if frames < 7:
        raise InvalidValueError(f"--frames must be >= 7 for SSIM, got {frames}")
    ref = _sequences(args.reference, args.asf, pipeline) if args.reference else None
    res, _ = evaluate_synthesis(model, args.num, frames, ref, seed=args.seed)
    res.update({"model": args.model, "num": args.num, "frames": frames, "seed": args.seed,
                "reference": list(args.reference or [])})
    _write_json(args.json, res)
    if args.json != "-":
        print(f"average largest SSIM vs generated {res['ssim_vs_generated']:.4f}"
              + (f", vs reference {res['ssim_vs_reference']:.4f}, training {res['ssim_training']:.4f}"
                 if ref is not None else "") + f" -> {args.json}")
    return 0


def _baseline_options(items: list[str]) -> dict:
    """``["erd.num_steps=500", ...]`` -> ``{"erd": {"num_steps": 500}}`` (values parsed as JSON when they can be)."""
    import json

    from ..errors import InvalidValueError

    out: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        method, dot, name = key.partition(".")
        if not sep or not dot or not method or not name:
            raise InvalidValueError(f"--baseline-option {item!r}: expected METHOD.NAME=VALUE, e.g. erd.num_steps=500")
        try:
            parsed = json.loads(value)
        except ValueError:
            parsed = value
        out.setdefault(method, {})[name] = parsed
    return out


def run_reproduce(args) -> int:
    import sys
    from dataclasses import replace

    from ..experiments.reproduce import ReproduceConfig, reproduce

    cfg = ReproduceConfig.quick() if args.quick else ReproduceConfig()
    changes = {}
    if args.actions:
        changes["actions"] = tuple(args.actions)
    if args.methods:
        changes["methods"] = tuple(args.methods)
        changes["sweep_methods"] = tuple(m for m in cfg.sweep_methods if m in args.methods)
    if args.states:
        changes["states"] = tuple(args.states)
    if args.table_states is not None:
        changes["table_states"] = args.table_states
    if args.seeds:
        changes["seeds"] = tuple(args.seeds)
    if args.epochs is not None:
        changes["adversarial_epochs"] = args.epochs
    if args.no_animation:
        changes["animate"] = False
    if args.baseline_seeds is not None:
        changes["baseline_seeds"] = args.baseline_seeds
    if args.baseline_option:
        changes["baseline_options"] = _baseline_options(args.baseline_option)
    cfg = replace(cfg, **changes)
    cfg.validate()
    results = reproduce(args.data_dir, args.out, cfg, log=lambda s: print(s, file=sys.stderr, flush=True))
    print(f"wrote {args.out}/tables.md, results.json, CSVs and figures in {results['seconds']:.0f} s")
    return 0
