"""``posehmm sample``: generate motion from a model file and write it as motion files."""

from __future__ import annotations

from pathlib import Path


def register(sub) -> None:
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
    p.set_defaults(func=run_sample, x64=True)


def run_sample(args) -> int:
    from ..errors import InvalidValueError

    if args.num < 1 or args.frames < 1:
        raise InvalidValueError(f"--num and --frames must be >= 1, got {args.num}, {args.frames}")
    import numpy as np

    from .._files import atomic_savez, atomic_write_text
    from ..data.io import skeleton_from_record
    from ..data.skeleton import AsfSkeleton, BvhSkeleton
    from ..data.writers import format_amc, format_asf
    from ..models.io import load
    from ._common import pipeline_of

    model = load(args.model)
    pipeline = pipeline_of(model, args.model)
    skeleton = skeleton_from_record((model.data_info or {}).get("skeleton"))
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
    samples = model.sample(args.seed, args.num, args.frames)      # the same draws as model.sample(seed)
    motions = [pipeline.inverse(np.asarray(x), skeleton=skeleton, source=f"sample_{i:03d}")
               for i, x in enumerate(samples.x)]
    arrays = {"x": np.asarray(samples.x), "channels": np.stack([m.channels for m in motions]),
              "channel_names": np.array(motions[0].channel_names), "feature_names": np.array(pipeline.feature_names),
              "frame_rate": np.array(pipeline.frame_rate), "seed": np.array(args.seed)}
    if samples.states is not None:
        arrays["states"] = np.asarray(samples.states)
    if samples.theta is not None:
        arrays["transition_matrices"] = np.asarray(samples.theta.transition_matrix)
        arrays["means"] = np.asarray(samples.theta.means)
    written = [atomic_savez(out / "samples.npz", arrays)]
    if fmt == "amc":
        written.append(atomic_write_text(out / "skeleton.asf", format_asf(skeleton)))
        for i, m in enumerate(motions):
            written.append(atomic_write_text(out / f"sample_{i:03d}.amc", format_amc(m, skeleton, asf_name="skeleton.asf")))
    elif fmt == "bvh":
        from ..data.writers import write_bvh

        for i, m in enumerate(motions):
            written.append(write_bvh(out / f"sample_{i:03d}.bvh", m, skeleton))
    if args.gif:
        from ..viz.animate import animate_motions

        written.append(animate_motions(motions[:4], out / "samples.gif", fps=pipeline.frame_rate))
    for p in written:
        print(p)
    return 0
