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
from ._options import (POLICY, add_force, add_json, add_quiet, bounded_type, check_json_output, check_output,
                       int_at_least, positive_float)


def kind_flags() -> dict[str, tuple[str, object, object, list[str]]]:
    """``{flag: (field, Flag, Bounds, kinds)}``: every flag the kinds' configuration fields declare
    (:mod:`posehmm.configs`), with the kinds that take it, in registry order."""
    import dataclasses

    from ..configs import fields

    out: dict[str, tuple] = {}
    for kind in registry.kinds():
        for cls in registry.config_classes(kind):
            for f in dataclasses.fields(cls):
                fl = fields.flag(f)
                if fl is None:
                    continue
                entry = out.setdefault(fl.name, (f.name, fl, fl.bounds or fields.bounds(f), []))
                if kind not in entry[3]:
                    entry[3].append(kind)
    return out


def _field(kind: str, name: str):
    """The dataclass field ``name`` of a kind's configs (None for a kind whose configs lack it)."""
    for cls in registry.config_classes(kind):
        if name in cls.__dataclass_fields__:
            return cls.__dataclass_fields__[name]
    return None


def _size_bounds():
    """``(states, size)``: the :class:`~posehmm.configs.fields.Bounds` of ``--states`` (the HMM
    family's ``num_states``, at least 2) and of ``--size`` (the loosest over the baselines' size
    fields; each kind's own is checked in :func:`_kind_options`)."""
    from ..configs import fields

    states = [fields.bounds(f) for k in registry.kinds() if registry.info(k).uses_states
              and (f := _field(k, "num_states")) is not None]
    sizes = [fields.bounds(f) for k in registry.kinds() if not registry.info(k).uses_states
             and (f := _field(k, registry.info(k).size)) is not None]
    return (states[0]._replace(low=max(2, max(b.low for b in states)), high=min(b.high for b in states)),
            sizes[0]._replace(low=min(b.low for b in sizes), high=max(b.high for b in sizes)))


def _for_kinds(kinds: list[str]) -> str:
    """``"hmm, hhmm-m, hhmm-a"``, or ``"--method adversarial (hhmm-a)"`` for one kind."""
    if len(kinds) > 1:
        return ", ".join(kinds)
    entry = registry.info(kinds[0])
    return f"--method {entry.aliases[0]} ({entry.name})" if entry.aliases else f"--method {entry.name}"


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
    for name, (dest, fl, bounds, kinds) in kind_flags().items():
        spec = bounded_type(bounds)
        if fl.metavar and "action" not in spec:
            spec["metavar"] = fl.metavar
        f.add_argument(name, dest=dest, default=None, help=f"{', '.join(kinds)}: {fl.help}", **spec)
    checkpointing = [k for k in registry.kinds() if registry.info(k).checkpoints]
    recommended = {k: registry.info(k).recommended for k in registry.kinds() if registry.info(k).recommended}
    shown = "; ".join(f"{', '.join(k for k, v in recommended.items() if v == opts)}: "
                      + " ".join(_flag_text(n, v) for n, v in opts.items())
                      for opts in {repr(v): v for v in recommended.values()}.values())
    f.add_argument("--paper", action="store_true",
                   help="the model exactly as the paper states it: frame-wise emissions and Algorithm 1 with no "
                        "per-sequence transform (--deltas 0, no --centre). Without it, every kind starts from the "
                        f"settings that work best on people absent from training ({shown}); any flag given "
                        "overrides either")
    f.add_argument("--resume", action="store_true",
                   help=f"{', '.join(checkpointing)}: continue from the checkpoint MODEL.checkpoint/ (written every "
                        "epoch; kept when a run is interrupted) and replace MODEL")
    f.add_argument("--log-dir", default=None, metavar="DIR",
                   help=f"{', '.join(checkpointing)}: write the training log there, adversarial_log.json (config, "
                        "per-epoch losses, D accuracy, gradient norms, the hyperparameters' distance from the HHMM-M "
                        "start, generated-sample statistics against the data, velocity spectra) and "
                        "adversarial_log.png (its curves); a new or empty folder, or --force")
    from ..configs import fields
    from ..configs.hmm import MAX_SEED

    states_bounds, size_bounds = _size_bounds()
    f.add_argument("--states", default=10, **bounded_type(states_bounds),
                   help=f"number of hidden states Q, {fields.describe(states_bounds).removeprefix('be an int ')} "
                        f"(default 10; "
                        f"{', '.join(k for k in registry.kinds() if registry.info(k).uses_states)}; the baselines "
                        f"have their own size: --size)")
    sized = [k for k in registry.kinds() if not registry.info(k).uses_states]
    f.add_argument("--size", default=None, metavar="N", **bounded_type(size_bounds),
                   help="the size of a baseline: " + "; ".join(
                       f"{k}: {registry.info(k).size}" + (f" (default {fld.default})"
                                           if (fld := _field(k, registry.info(k).size)) else "") for k in sized))
    f.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write (.npz)")
    f.add_argument("--seed", default=0, **bounded_type(fields.Bounds("int", 0, MAX_SEED)),
                   help=f"random seed of the initialisation, an int in [0, {MAX_SEED}] (default 0)")
    f.add_argument("--fps", type=positive_float, default=30.0, help="model frame rate after downsampling (default 30)")
    f.add_argument("--window", type=int_at_least(2), default=None,
                   help="cut sequences into windows of this many frames (default: whole sequences)")
    add_json(f, "a summary of the fit")
    add_quiet(f)
    add_force(f)
    f.set_defaults(func=run_fit, x64=True)


def _flag_text(name: str, value) -> str:
    """``--deltas 2`` / ``--centre`` for a recommended option (its flag and value)."""
    flag = "--" + name.replace("_", "-")
    if isinstance(value, bool):
        return flag if value else f"--no-{flag[2:]}"
    if isinstance(value, (tuple, list)):
        return f"{flag} {','.join(map(str, value))}"
    return f"{flag} {value:g}" if isinstance(value, float) else f"{flag} {value}"


def _kind_options(args, kind: str, out: Path) -> dict:
    """Constructor arguments of the kind beyond its size and ``seed``, from the flags its configs
    declare (:func:`kind_flags`); a flag of another kind is an error naming the kinds that take it."""
    from ..errors import InvalidValueError

    entry = registry.info(kind)
    options: dict = {}
    if args.size is not None:
        if entry.uses_states:
            sized = [k for k in registry.kinds() if not registry.info(k).uses_states]
            raise InvalidValueError(f"--size: only for the baselines {', '.join(sized)}; {kind} uses --states")
        from ..configs import fields

        f = _field(kind, entry.size)
        options[entry.size] = args.size if f is None else fields.coerce(f"--size (the {entry.size} of {kind})",
                                                                        args.size, fields.bounds(f))
    refused: dict[str, list[str]] = {}
    for name, (dest, _, _, kinds) in kind_flags().items():
        value = getattr(args, dest)
        if value is None:
            continue
        if kind in kinds:
            options[dest] = value
        else:
            refused.setdefault(_for_kinds(kinds), []).append(name)
    checkpointing = [k for k in registry.kinds() if registry.info(k).checkpoints]
    for name, given in (("--resume", args.resume), ("--log-dir", args.log_dir is not None)):
        if given and not entry.checkpoints:
            refused.setdefault(_for_kinds(checkpointing), []).append(name)
    if refused:
        where, names = next(iter(refused.items()))
        raise InvalidValueError(f"{', '.join(names)}: only for {where}, not {kind}")
    given = dict(options)
    options = {**({} if args.paper else entry.recommended), **options}
    if given.get("delta_windows") and "deltas" not in given:    # one delta per window given
        from ..configs.hmm import parse_windows

        options["deltas"] = len(parse_windows(given["delta_windows"]))
    if given.get("centre") and "subject_offset" not in given:
        options.pop("subject_offset", None)      # --centre asks for the transform instead of the subject level
    if given.get("subject_offset"):                 # the subject level instead of the transform
        if "centre" not in given:
            options.pop("centre", None)
        if "scale_floor" not in given:
            options.pop("scale_floor", None)     # the recommended floor belongs to the transform
    if not options.get("centre") and not options.get("subject_offset"):
        if given.get("scale_floor") is not None:
            raise InvalidValueError("--scale-floor: only with the per-sequence transform (--centre) or the subject "
                                    "level (--subject-offset); --paper turns both off")
        options.pop("scale_floor", None)
    if entry.checkpoints:
        options.update(resume=args.resume, checkpoint_dir=str(out.with_name(out.name + ".checkpoint")))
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
    if "checkpoint_dir" in options:          # written as the fit runs (for --resume): locked, not deferred
        from .._files import OutputClaimedError, claim

        try:
            claim(options["checkpoint_dir"], "--out (its checkpoint folder)", defer=False)
        except OutputClaimedError as exc:
            raise InvalidValueError(str(exc)) from None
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
    per_file = [pipeline.transform_many([m]) for m in motions]
    seqs = [w for ws in per_file for w in ws]
    groups = [i for i, ws in enumerate(per_file) for _ in ws]        # the windows of one file: one take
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
    model.fit(seqs, progress=not args.quiet, **({"groups": groups} if model.accepts_groups else {}))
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
    hierarchy = model.hierarchy()
    if hierarchy:
        summary["hierarchy"] = hierarchy
    details = getattr(model.info, "details", None)
    if hasattr(details, "history"):  # hhmm-a: per-epoch D/G losses, D accuracy and diagnostics
        summary["history"] = details.history()
    if log_dir is not None:
        _write_log(log_dir, details.log(), f"HHMM-A, Q={args.states}, seed {args.seed}")
        summary["log_dir"] = str(log_dir)
    size_name = registry.info(kind).size
    size = f"Q={args.states}" if registry.info(kind).uses_states else f"{size_name}={getattr(model, size_name, '?')}"
    report(args.json, summary, f"fitted {model.kind} ({size}) on {len(seqs)} sequences / {total} frames, "
                               f"D={seqs[0].shape[1]}: {info['iterations']} iterations, objective "
                               f"{info['objective']:.6g}, {info['seconds']:.1f} s -> {out}")
    return 0
