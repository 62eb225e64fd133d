"""``posehmm fit``: preprocess mocap files and train a model of any registered kind.

``fit`` reads raw mocap files (or the embedded synthetic demo data, ``FILES = demo``), fits the
preprocessing pipeline (method.md §5.2), trains the ``--method`` kind of :mod:`posehmm.registry`
and writes a model file that stores the pipeline and the training skeleton. A new model kind
needs no change here: register it (see :mod:`posehmm.registry`) and ``--method`` accepts it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import registry
from ._common import DEMO, load_motions, report
from ._options import (POLICY, add_force, add_json, add_quiet, check_json_output, check_output, int_at_least,
                       non_negative_float, odd_int, positive_float)

ADVERSARIAL_FLAGS = ("--discriminator", "--epochs", "--resume", "--log-dir", "--anchor", "--learn", "--smoothing",
                     "--learning-rate", "--compare")
LEARNABLE = ("pi", "sigma", "eta", "mu0", "s0")          # posehmm.learn.adversarial.LEARNABLE (not imported: --help stays fast)


def _learn_list(text: str) -> tuple[str, ...]:
    import argparse

    names = tuple(t.strip() for t in text.split(",") if t.strip())
    bad = [n for n in names if n not in LEARNABLE]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of {', '.join(LEARNABLE)}, got {text!r}")
    return names


def register(sub) -> None:
    kinds = "; ".join(f"{registry.info(k).name}: {registry.info(k).description}" for k in registry.kinds())
    f = sub.add_parser("fit", help="fit an HHMM (or a plain HMM or a baseline) to mocap files and write a model file",
                       description="Read mocap files (AMC needs its ASF: --asf, or NN.asf beside the file; "
                                   "'demo' = the embedded synthetic walking data), fit the preprocessing "
                                   "pipeline and a model, and write MODEL (.npz with JSON metadata). " + POLICY)
    f.add_argument("files", nargs="+", metavar="FILES", help="motion files (.amc, .bvh, exp-map .txt) or 'demo'")
    f.add_argument("--asf", help="ASF skeleton for AMC files")
    f.add_argument("--method", default="hhmm-m", choices=registry.spellings(), metavar="KIND",
                   help=f"model kind (default hhmm-m). {kinds}. Aliases: ml = hhmm-m, adversarial = hhmm-a")
    f.add_argument("--discriminator", choices=("hmm", "cnn"), default=None,
                   help="hhmm-a: HMM-pair (default) or temporal-CNN discriminator")
    f.add_argument("--epochs", type=int_at_least(1), default=None, help="hhmm-a: training epochs (default 120)")
    f.add_argument("--resume", action="store_true",
                   help="hhmm-a: continue from the checkpoint MODEL.checkpoint/ (written every epoch; kept "
                        "when a run is interrupted) and replace MODEL")
    f.add_argument("--log-dir", default=None, metavar="DIR",
                   help="hhmm-a: write the training log there, adversarial_log.json (config, per-epoch losses, "
                        "D accuracy, gradient norms, the hyperparameters' distance from the HHMM-M start, "
                        "generated-sample statistics against the data, velocity spectra) and adversarial_log.png "
                        "(its curves); a new or empty folder, or --force")
    f.add_argument("--learning-rate", type=positive_float, default=None, metavar="LR",
                   help="hhmm-a: learning rate of the generator and of the HMM-pair discriminator (default 0.05, "
                        "method.md §3.2; the CNN discriminator has its own)")
    f.add_argument("--anchor", type=non_negative_float, default=None, metavar="LAMBDA",
                   help="hhmm-a: weight of a quadratic pull of the hyperparameters towards the HHMM-M start "
                        "(default 0: none; docs/adversarial.md)")
    f.add_argument("--learn", type=_learn_list, default=None, metavar="LIST",
                   help=f"hhmm-a: the parameters the adversarial phase moves, comma-separated from "
                        f"{','.join(LEARNABLE)} (default all)")
    f.add_argument("--smoothing", type=odd_int, default=None, metavar="K",
                   help="hhmm-a: the discriminator sees real and generated sequences through a K-frame moving "
                        "average (odd; default 1 = as they are)")
    f.add_argument("--compare", choices=("frames", "mean_path"), default=None,
                   help="hhmm-a: what of a generated sequence the discriminator judges: its sampled frames "
                        "(default, method.md §3.2) or its noise-free state-mean path")
    f.add_argument("--states", type=int_at_least(2), default=10,
                   help="number of hidden states Q, >= 2 (default 10; hmm, hhmm-m, hhmm-a; the baselines have "
                        "their own size: --size)")
    f.add_argument("--size", type=int_at_least(1), default=None, metavar="N",
                   help="baselines: hidden units of crbm (default 100), erd (128) and tsbn (100); latent "
                        "dimensions of gpdm (3)")
    f.add_argument("--centre", action="store_true",
                   help="hmm, hhmm-m, hhmm-a: centre every sequence on its observed mean before fitting, scoring and "
                        "imputing (the mean is added back to imputations; samples stay in the centred coordinates): "
                        "carries a model over to subjects it was not trained on (docs/cross_subject.md). Default "
                        "off: Algorithm 1 as the paper states it")
    f.add_argument("--scale-floor", type=positive_float, default=None, metavar="S",
                   help="with --centre, also divide each channel by max(its observed std, S) per sequence "
                        "(z-units; 1 is a good start)")
    f.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write (.npz)")
    f.add_argument("--seed", type=int_at_least(0), default=0, help="random seed of the initialisation (default 0)")
    f.add_argument("--fps", type=positive_float, default=30.0, help="model frame rate after downsampling (default 30)")
    f.add_argument("--window", type=int_at_least(2), default=None,
                   help="cut sequences into windows of this many frames (default: whole sequences)")
    add_json(f, "a summary of the fit")
    add_quiet(f)
    add_force(f)
    f.set_defaults(func=run_fit, x64=True)


SIZE_OPTION = {"crbm": "num_hidden", "erd": "num_hidden", "tsbn": "num_hidden", "gpdm": "latent_dim"}
"""The constructor argument ``--size`` sets, per baseline kind."""


def _kind_options(args, kind: str, out: Path) -> dict:
    """Constructor arguments of the kind beyond ``num_states`` and ``seed`` (hhmm-a's flags, a baseline's size)."""
    from ..errors import InvalidValueError

    if args.size is not None:
        if kind not in SIZE_OPTION:
            raise InvalidValueError(f"--size: only for the baselines {', '.join(SIZE_OPTION)}; {kind} uses --states")
        size = {SIZE_OPTION[kind]: args.size}
    else:
        size = {}

    values = (args.discriminator, args.epochs, args.resume or None, args.log_dir, args.anchor, args.learn,
              args.smoothing, args.learning_rate, args.compare)
    given = [flag for flag, v in zip(ADVERSARIAL_FLAGS, values) if v is not None]
    if kind != "hhmm-a":
        if given:
            raise InvalidValueError(f"{', '.join(given)}: only for --method adversarial (hhmm-a)")
        return size
    options = {"discriminator": args.discriminator or "hmm", "epochs": 120 if args.epochs is None else args.epochs,
               "resume": args.resume, "checkpoint_dir": str(out.with_name(out.name + ".checkpoint"))}
    for name in ("anchor", "learn", "smoothing", "learning_rate", "compare"):
        if getattr(args, name) is not None:
            options[name] = getattr(args, name)
    return options


def _write_log(folder: Path, log: dict, title: str) -> None:
    """``adversarial_log.json`` and ``adversarial_log.png`` in ``folder``, which appears whole or not at all."""
    import json

    from .._files import atomic_dir
    from ..experiments.protocol import json_safe
    from ..viz.training import plot_adversarial_log

    with atomic_dir(folder) as tmp:
        (tmp / "adversarial_log.json").write_text(json.dumps(json_safe(log), indent=1, allow_nan=False) + "\n")
        plot_adversarial_log(log, tmp / "adversarial_log.png", title=title)


def run_fit(args) -> int:
    from ..errors import InvalidValueError

    inputs = [f for f in args.files if f != DEMO] + [args.asf]
    out = check_output("--out", args.out, suffixes=(".npz",), inputs=inputs, force=args.force or args.resume)
    check_json_output(args, inputs + [out])
    kind = registry.canonical(args.method)
    options = _kind_options(args, kind, out)
    log_dir = None
    if args.log_dir is not None:
        log_dir = check_output("--log-dir", args.log_dir, suffixes=None, inputs=inputs + [out], force=args.force,
                               folder=True)
        ckpt = Path(options["checkpoint_dir"]).resolve()
        here = log_dir.resolve()
        if here == ckpt or ckpt.is_relative_to(here) or here.is_relative_to(ckpt):
            raise InvalidValueError(f"--log-dir {log_dir} overlaps the checkpoint folder {options['checkpoint_dir']} "
                                    "that --resume needs; choose another folder")
    if args.scale_floor is not None and not args.centre:
        raise InvalidValueError("--scale-floor: only with --centre")
    if args.centre:
        if not registry.model_class(kind).per_sequence_transform:
            supported = [k for k in registry.kinds() if registry.model_class(k).per_sequence_transform]
            raise InvalidValueError(f"--centre: only for {', '.join(supported)}, not {kind}")
        options["centre"] = True
        options["scale_floor"] = args.scale_floor or 0.0
    if args.resume:
        from ..learn.adversarial import CHECKPOINT_NAME

        ckpt = Path(options["checkpoint_dir"]) / CHECKPOINT_NAME
        if not ckpt.exists():
            raise InvalidValueError(f"--resume: no checkpoint {ckpt} to continue from; run without --resume")
    import numpy as np

    from ..data.io import skeleton_record
    from ..data.preprocess import Pipeline, PreprocessConfig

    motions = load_motions(args.files, args.asf)
    pipeline = Pipeline.fit(motions, PreprocessConfig(target_fps=args.fps, window=args.window))
    seqs = pipeline.transform_many(motions)
    if not seqs:
        raise InvalidValueError("preprocessing left no training sequence (files shorter than --window?)")
    short = [m for m in motions if pipeline.prepare(m)[0].num_frames < (args.window or 0)]
    if short:
        names = ", ".join(Path(str(m.source)).name for m in short[:3]) + (" ..." if len(short) > 3 else "")
        print(f"warning: {len(short)} of {len(motions)} file(s) have fewer than --window {args.window} frames at "
              f"{pipeline.frame_rate:g} fps and were linearly resampled (time-stretched) to {args.window}: {names}",
              file=sys.stderr)
    total = sum(s.shape[0] for s in seqs)
    if registry.info(kind).uses_states and args.states > total:
        raise InvalidValueError(f"--states {args.states} exceeds the number of training frames ({total})")
    model = registry.create(kind, num_states=args.states, seed=args.seed, **options)
    model.fit(seqs, progress=not args.quiet)
    model.data_info = {"files": [str(m.source) for m in motions] if args.files != [DEMO] else [DEMO],
                       "num_sequences": len(seqs), "num_frames": int(total),
                       "skeleton": skeleton_record(motions[0])}
    info = model.info.summary()
    if not all(np.isfinite(v) for v in info["objective_trace"]):
        raise InvalidValueError("the fit produced a non-finite objective")
    model.save(out, preprocessing=pipeline.to_dict())
    summary = {"method": kind, "kind": model.kind, "states": args.states,
               "iterations": info["iterations"], "converged": info["converged"],
               "objective": info["objective"], "seconds": info["seconds"],
               "num_sequences": len(seqs), "num_frames": int(total), "emission_dim": int(seqs[0].shape[1]),
               "seed": args.seed, "model": str(out)}
    details = getattr(model.info, "details", None)
    if hasattr(details, "history"):  # hhmm-a: per-epoch D/G losses, D accuracy and diagnostics
        summary["history"] = details.history()
    if log_dir is not None:
        _write_log(log_dir, details.log(), f"HHMM-A, Q={args.states}, seed {args.seed}")
        summary["log_dir"] = str(log_dir)
    size = f"Q={args.states}" if registry.info(kind).uses_states else \
        f"{SIZE_OPTION.get(kind, 'size')}={getattr(model, SIZE_OPTION.get(kind, ''), '?')}"
    report(args.json, summary, f"fitted {model.kind} ({size}) on {len(seqs)} sequences / {total} frames, "
                               f"D={seqs[0].shape[1]}: {info['iterations']} iterations, objective "
                               f"{info['objective']:.6g}, {info['seconds']:.1f} s -> {out}")
    return 0
