"""``posehmm fit``, ``posehmm score`` and ``posehmm sample``.

``fit`` reads raw mocap files (or the embedded synthetic demo data, ``FILES = demo``), fits the
preprocessing pipeline (method.md §5.2), trains a model with the chosen ``--method`` and writes a
model file that stores the pipeline and the training skeleton. ``score`` and ``sample`` read such
a file. JAX and the model code are imported inside the handlers, so ``posehmm --help`` stays fast.

Adding a learning method: put ``"name": "package.module:function"`` in :data:`TRAINERS`; the
function is called as ``function(sequences, *, num_states, seed, callback)`` with the
preprocessed ``(T_n, D)`` sequences and must return a fitted model with ``save`` and ``info``
(e.g. :class:`~posehmm.models.hhmm.HHMM` of kind ``"hhmm-a"``).
"""

from __future__ import annotations


import importlib
import json
import sys
from pathlib import Path

# --method name -> "module:function" (see the module docstring).
TRAINERS: dict[str, str] = {
    "ml": "posehmm.cli.fit:train_ml",
    "hmm": "posehmm.cli.fit:train_hmm",
    "adversarial": "posehmm.learn.adversarial:train_adversarial",
    "crbm": "posehmm.cli.fit:train_crbm",
    "erd": "posehmm.cli.fit:train_erd",
    "gpdm": "posehmm.cli.fit:train_gpdm",
}

DEMO = "demo"


def register(sub) -> None:
    f = sub.add_parser("fit", help="fit an HHMM (or a plain HMM) to mocap files and write a model file",
                       description="Read mocap files (AMC needs its ASF: --asf, or NN.asf beside the file; "
                                   "'demo' = the embedded synthetic walking data), fit the preprocessing "
                                   "pipeline and a model, and write MODEL (.npz with JSON metadata).")
    f.add_argument("files", nargs="+", metavar="FILES", help="motion files (.amc, .bvh, exp-map .txt) or 'demo'")
    f.add_argument("--asf", help="ASF skeleton for AMC files")
    f.add_argument("--method", default="ml", choices=sorted(TRAINERS),
                   help="ml: HHMM-M (Algorithm 1); hmm: plain Gaussian HMM by Baum-Welch; adversarial: "
                        "HHMM-A started from HHMM-M (default ml)")
    f.add_argument("--discriminator", choices=("hmm", "cnn"), default=None,
                   help="adversarial: HMM-pair (default) or temporal-CNN discriminator")
    f.add_argument("--epochs", type=int, default=None, help="adversarial: training epochs (default 120)")
    f.add_argument("--resume", action="store_true",
                   help="adversarial: continue from the checkpoint MODEL.checkpoint/ (written every epoch)")
    f.add_argument("--states", type=int, default=10, help="number of hidden states Q (default 10)")
    f.add_argument("--out", required=True, metavar="MODEL", help="model file to write")
    f.add_argument("--seed", type=int, default=0, help="random seed of the initialisation (default 0)")
    f.add_argument("--fps", type=float, default=30.0, help="model frame rate after downsampling (default 30)")
    f.add_argument("--window", type=int, default=None,
                   help="cut sequences into windows of this many frames (default: whole sequences)")
    f.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(func=run_fit)

    s = sub.add_parser("score", help="per-frame held-out log-likelihood of mocap files under a model",
                       description="Preprocess FILES with the model's stored pipeline and report the per-frame "
                                   "log-likelihood (HHMM: theta MAP-adapted to each sequence by default).")
    s.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
    s.add_argument("files", nargs="+", metavar="FILES", help="motion files or 'demo'")
    s.add_argument("--asf", help="ASF skeleton for AMC files")
    s.add_argument("--no-adapt", action="store_true", help="HHMM: score at the prior mean instead of adapting")
    s.add_argument("--mc", type=int, default=0, metavar="S",
                   help="HHMM: Monte Carlo estimate over S draws theta ~ prior (needs --seed)")
    s.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo draws (default 0)")
    s.add_argument("--json", action="store_true", help="print JSON (default: a text summary)")
    s.set_defaults(func=run_score)

    p = sub.add_parser("sample", help="generate motion from a model file",
                       description="Draw theta ~ prior, then states, then frames; map back to channels with the "
                                   "stored pipeline; write DIR/samples.npz and one AMC (or BVH) file per "
                                   "sequence in the training skeleton, optionally a GIF.")
    p.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
    p.add_argument("--num", type=int, default=4, help="number of sequences (default 4)")
    p.add_argument("--frames", type=int, default=120, help="frames per sequence (default 120)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--format", default="auto", choices=("auto", "amc", "bvh", "none"),
                   help="motion files to write (default: the training data's format)")
    p.add_argument("--gif", action="store_true", help="also write DIR/samples.gif (up to 4 sequences)")
    p.set_defaults(func=run_sample)


# ---------------------------------------------------------------------------------------------
# data
# ---------------------------------------------------------------------------------------------

def load_motions(files, asf=None):
    """Motions from ``files`` (``["demo"]`` = the embedded synthetic walking data)."""
    from ..data.io import read_motion

    if list(files) == [DEMO]:
        from ..datasets import demo_dataset

        return demo_dataset()
    if DEMO in files:
        from ..errors import InvalidValueError

        raise InvalidValueError("'demo' cannot be mixed with motion files")
    return [read_motion(f, asf=asf) for f in files]


def _skeleton_record(motions) -> dict | None:
    """The training skeleton as text (ASF, or a 1-frame BVH), so sampling can write motion files."""
    import numpy as np

    from ..data.motion import Motion
    from ..data.skeleton import AsfSkeleton, BvhSkeleton
    from ..data.writers import format_asf, format_bvh

    sk = motions[0].skeleton
    if isinstance(sk, AsfSkeleton):
        return {"format": "asf", "text": format_asf(sk)}
    if isinstance(sk, BvhSkeleton):
        m = motions[0]
        return {"format": "bvh", "text": format_bvh(Motion(np.zeros((1, m.num_channels)), m.channel_names,
                                                           m.frame_rate, skeleton=sk), sk)}
    return None


def _skeleton_from_record(rec):
    if not isinstance(rec, dict) or "text" not in rec:
        return None
    if rec.get("format") == "asf":
        from ..data.asf_amc import parse_asf

        return parse_asf(rec["text"], source="<model skeleton>")
    if rec.get("format") == "bvh":
        from ..data.bvh import parse_bvh

        return parse_bvh(rec["text"], source="<model skeleton>").skeleton
    return None


def _pipeline_of(model, path):
    from ..data.preprocess import Pipeline
    from ..errors import ModelFileError

    if not model.preprocessing:
        raise ModelFileError(f"{path} stores no preprocessing pipeline; it cannot read raw mocap files")
    return Pipeline.from_dict(model.preprocessing, where=str(path))


# ---------------------------------------------------------------------------------------------
# trainers
# ---------------------------------------------------------------------------------------------

def train_ml(sequences, *, num_states: int, seed: int, callback=None):
    """HHMM-M with the library defaults."""
    from ..models.hhmm import HHMM

    return HHMM(num_states=num_states, seed=seed).fit(sequences, callback=callback)


def train_hmm(sequences, *, num_states: int, seed: int, callback=None):
    """The plain-HMM baseline (Baum-Welch)."""
    from ..models.gaussian_hmm import GaussianHMM

    return GaussianHMM(num_states=num_states, seed=seed).fit(sequences, callback=callback)


class _BaselineInfo:
    """A baseline's training record in the summary form ``run_fit`` prints."""

    def __init__(self, method: str, info):
        self.method, self.info = method, info

    def __getattr__(self, name):  # loss, seconds, num_iters, extra: the baseline's own record
        return getattr(self.__dict__["info"], name)

    def summary(self) -> dict:
        loss = [float(v) for v in self.info.loss]
        return {"method": self.method, "objective": loss[-1] if loss else None, "objective_trace": loss,
                "iterations": int(self.info.num_iters), "converged": True, "seconds": float(self.info.seconds)}


def _train_baseline(method: str, sequences, *, seed: int, progress: bool = True):
    """A comparison method of :mod:`posehmm.baselines` with its defaults (``--states`` does not apply)."""
    from ..baselines import METHODS

    model = METHODS[method](seed=seed).fit(list(sequences), progress=progress)
    model.kind = method
    model.info = _BaselineInfo(method, model.info)
    return model


def train_crbm(sequences, *, num_states: int, seed: int, callback=None, progress: bool = True):
    """CRBM baseline (Taylor, Hinton & Roweis 2006)."""
    return _train_baseline("crbm", sequences, seed=seed, progress=progress)


def train_erd(sequences, *, num_states: int, seed: int, callback=None, progress: bool = True):
    """ERD baseline (Fragkiadaki et al. 2015)."""
    return _train_baseline("erd", sequences, seed=seed, progress=progress)


def train_gpdm(sequences, *, num_states: int, seed: int, callback=None, progress: bool = True):
    """GPDM baseline (Wang, Fleet & Hertzmann 2008)."""
    return _train_baseline("gpdm", sequences, seed=seed, progress=progress)


def resolve_trainer(method: str):
    from ..errors import InvalidValueError

    if method not in TRAINERS:
        raise InvalidValueError(f"unknown --method {method!r}; choose one of {', '.join(sorted(TRAINERS))}")
    module, _, name = TRAINERS[method].partition(":")
    return getattr(importlib.import_module(module), name)


# ---------------------------------------------------------------------------------------------
# handlers
# ---------------------------------------------------------------------------------------------

def _enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _method_options(args, out: Path) -> dict:
    """Keyword arguments a trainer takes beyond the common ones (only ``--method adversarial``)."""
    from ..errors import InvalidValueError

    given = [flag for flag, v in (("--discriminator", args.discriminator), ("--epochs", args.epochs),
                                  ("--resume", args.resume or None)) if v is not None]
    if args.method != "adversarial":
        if given:
            raise InvalidValueError(f"{', '.join(given)}: only for --method adversarial")
        return {"progress": not args.quiet} if args.method in ("crbm", "erd", "gpdm") else {}
    return {"discriminator": args.discriminator or "hmm", "epochs": 120 if args.epochs is None else args.epochs,
            "resume": args.resume, "checkpoint_dir": str(out.with_name(out.name + ".checkpoint")),
            "progress": not args.quiet}


def run_fit(args) -> int:
    from ..errors import InvalidValueError

    if args.states < 1:
        raise InvalidValueError(f"--states must be >= 1, got {args.states}")
    out = Path(args.out)
    if out.is_dir():
        raise InvalidValueError(f"--out {out} is a folder; give a model file name such as model.npz")
    if not out.parent.exists():
        raise FileNotFoundError(2, "No such file or directory", str(out.parent))
    trainer = resolve_trainer(args.method)
    options = _method_options(args, out)
    _enable_x64()
    import numpy as np
    from tqdm import tqdm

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
    if args.states > total:
        raise InvalidValueError(f"--states {args.states} exceeds the number of training frames ({total})")
    bar = tqdm(desc=f"fit {args.method} Q={args.states}", unit="iter", file=sys.stderr, disable=args.quiet,
               leave=False)

    def progress(it, value):
        bar.update(1)
        bar.set_postfix(objective=f"{value:.6g}")

    try:
        model = trainer(seqs, num_states=args.states, seed=args.seed, callback=progress, **options)
    finally:
        bar.close()
    model.data_info = {"files": [str(m.source) for m in motions] if args.files != [DEMO] else [DEMO],
                       "num_sequences": len(seqs), "num_frames": int(total),
                       "skeleton": _skeleton_record(motions)}
    model.save(out, preprocessing=pipeline.to_dict())
    info = model.info.summary()
    summary = {"method": args.method, "kind": model.kind, "states": args.states,
               "iterations": info["iterations"], "converged": info["converged"],
               "objective": info["objective"], "seconds": info["seconds"],
               "num_sequences": len(seqs), "num_frames": int(total), "emission_dim": int(seqs[0].shape[1]),
               "seed": args.seed, "model": str(out)}
    if not all(np.isfinite(v) for v in info["objective_trace"]):
        raise InvalidValueError("the fit produced a non-finite objective")
    history = getattr(getattr(model.info, "details", None), "history", None)
    if callable(history):  # adversarial: per-epoch D/G losses and D accuracy
        summary["history"] = history()
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"fitted {model.kind} (Q={args.states}) on {len(seqs)} sequences / {total} frames, D={seqs[0].shape[1]}: "
              f"{info['iterations']} iterations, objective {info['objective']:.6g}, {info['seconds']:.1f} s -> {out}")
    return 0


def run_score(args) -> int:
    from ..errors import InvalidValueError

    if args.mc < 0:
        raise InvalidValueError(f"--mc must be >= 0, got {args.mc}")
    _enable_x64()
    import jax

    from ..models.io import load

    model = load(args.model)
    hierarchical = hasattr(model, "hyper")
    if not hasattr(model, "score"):
        raise InvalidValueError(f"{args.model}: a {model.kind} model has no likelihood to score; "
                                "score works on hmm, hhmm-m and hhmm-a models")
    if not hierarchical and (args.mc or args.no_adapt):
        flag = "--mc" if args.mc else "--no-adapt"
        raise InvalidValueError(f"{flag}: only for hierarchical models (hhmm-m, hhmm-a); {args.model} is a "
                                f"{model.kind} model with one fixed set of parameters")
    pipeline = _pipeline_of(model, args.model)
    motions = load_motions(args.files, args.asf)
    sources, seqs = [], []
    for m in motions:
        for s in pipeline.transform_many([m]):
            sources.append(str(m.source))
            seqs.append(s)
    if not seqs:
        raise InvalidValueError("preprocessing left no sequence to score")
    score = model.score(seqs, adapt=not args.no_adapt, num_samples=args.mc,
                        key=jax.random.PRNGKey(args.seed) if args.mc else None)
    result = {"model": str(args.model), "kind": model.kind, "adapted": hierarchical and not args.no_adapt and not args.mc,
              "monte_carlo_samples": args.mc,
              "per_frame_log_likelihood": score.per_frame_log_likelihood,
              "per_sequence": [{"source": src, "frames": int(t), "log_likelihood": float(ll),
                                "per_frame_log_likelihood": float(pf)}
                               for src, t, ll, pf in zip(sources, score.num_frames, score.log_likelihood,
                                                         score.per_sequence)]}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"per-frame log-likelihood {score.per_frame_log_likelihood:.6g} over {len(seqs)} sequences")
        for row in result["per_sequence"]:
            print(f"  {row['per_frame_log_likelihood']:12.6g}  {row['frames']:5d} frames  {row['source']}")
    return 0


def run_sample(args) -> int:
    from ..errors import InvalidValueError

    if args.num < 1 or args.frames < 1:
        raise InvalidValueError(f"--num and --frames must be >= 1, got {args.num}, {args.frames}")
    _enable_x64()
    import jax
    import numpy as np

    from ..data.io import atomic_write_text
    from ..data.skeleton import AsfSkeleton, BvhSkeleton
    from ..data.writers import format_amc, format_asf
    from ..models.io import load

    model = load(args.model)
    pipeline = _pipeline_of(model, args.model)
    skeleton = _skeleton_from_record((model.data_info or {}).get("skeleton"))
    fmt = args.format
    if fmt == "auto":
        fmt = "amc" if isinstance(skeleton, AsfSkeleton) else "bvh" if isinstance(skeleton, BvhSkeleton) else "none"
    if fmt != "none" and skeleton is None:
        raise InvalidValueError(f"{args.model} stores no training skeleton; use --format none")
    if fmt == "amc" and not isinstance(skeleton, AsfSkeleton):
        raise InvalidValueError("--format amc needs an ASF training skeleton; the model has a BVH one")
    if args.gif and skeleton is None:
        raise InvalidValueError("--gif needs a training skeleton stored in the model")
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InvalidValueError(f"--out {out} exists and is not an empty directory; choose a new one "
                                "(sample never overwrites files)")
    out.mkdir(parents=True, exist_ok=True)
    samples = model.sample(jax.random.PRNGKey(args.seed), args.num, args.frames)
    motions = [pipeline.inverse(np.asarray(x), skeleton=skeleton, source=f"sample_{i:03d}")
               for i, x in enumerate(samples.x)]
    written = []
    arrays = {"x": np.asarray(samples.x), "states": np.asarray(samples.states),
              "channels": np.stack([m.channels for m in motions]),
              "transition_matrices": np.asarray(samples.theta.transition_matrix),
              "means": np.asarray(samples.theta.means),
              "channel_names": np.array(motions[0].channel_names), "feature_names": np.array(pipeline.feature_names),
              "frame_rate": np.array(pipeline.frame_rate), "seed": np.array(args.seed)}
    npz = out / "samples.npz"
    _atomic_npz(npz, arrays)
    written.append(npz)
    if fmt == "amc":
        written.append(atomic_write_text(out / "skeleton.asf", format_asf(skeleton)))
        for i, m in enumerate(motions):
            written.append(atomic_write_text(out / f"sample_{i:03d}.amc", format_amc(m, skeleton, asf_name="skeleton.asf")))
    elif fmt == "bvh":
        from ..data.writers import write_bvh

        for i, m in enumerate(motions):
            written.append(write_bvh(out / f"sample_{i:03d}.bvh", m, skeleton))
    if args.gif:
        if skeleton is None:
            raise InvalidValueError("--gif needs a training skeleton stored in the model")
        from ..viz.animate import animate_motions

        written.append(animate_motions(motions[:4], out / "samples.gif", fps=pipeline.frame_rate))
    for p in written:
        print(p)
    return 0


def _atomic_npz(path: Path, arrays: dict) -> None:
    from .._files import atomic_savez

    atomic_savez(path, arrays)
