"""``posehmm sample``: generate motion from a model file and write it as motion files.

AMC files carry no frame rate and are read at the CMU convention of 120 fps, so AMC samples are
resampled to 120 fps on write (``samples.npz`` keeps the model's own rate); BVH stores its frame
time and is written at the model's rate.
"""

from __future__ import annotations

from ._options import POLICY, add_force, add_quiet, check_output, int_at_least


def register(sub) -> None:
    p = sub.add_parser("sample", help="generate motion from a model file",
                       description="Draw theta ~ prior, then states, then frames; map back to channels with the "
                                   "stored pipeline; write DIR/samples.npz and one AMC (at 120 fps, the AMC "
                                   "convention) or BVH file per sequence in the training skeleton, optionally a "
                                   "GIF. " + POLICY)
    p.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
    p.add_argument("--num", type=int_at_least(1), default=4, help="number of sequences (default 4)")
    p.add_argument("--frames", type=int_at_least(1), default=120,
                   help="frames per sequence at the model's frame rate (default 120)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="random seed (default 0)")
    p.add_argument("--format", default="auto", choices=("auto", "amc", "bvh", "none"),
                   help="motion files to write (default: the training data's format)")
    p.add_argument("--gif", action="store_true", help="also write DIR/samples.gif (up to 4 sequences)")
    add_quiet(p)
    add_force(p)
    p.set_defaults(func=run_sample, x64=True)


def run_sample(args) -> int:
    from ..errors import InvalidValueError

    out = check_output("--out", args.out, suffixes=None, inputs=[args.model], force=args.force, folder=True)
    import numpy as np

    from .._files import atomic_dir, atomic_savez, atomic_write_text
    from ..data.asf_amc import CMU_FRAME_RATE
    from ..data.io import skeleton_from_record
    from ..data.skeleton import AsfSkeleton, BvhSkeleton
    from ..data.writers import format_amc, format_asf, write_bvh
    from ..models.io import load
    from ._common import Stages, pipeline_of

    with Stages("sample", ["load model", "sample", "write"], quiet=args.quiet) as stages:
        stages.step("load model")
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
        stages.step("sample")
        samples = model.sample(args.seed, args.num, args.frames)      # the same draws as model.sample(seed)
        motions = [pipeline.inverse(np.asarray(x), skeleton=skeleton, source=f"sample_{i:03d}", wrap=False)
                   for i, x in enumerate(samples.x)]
        stages.step("write")
        names = []
        with atomic_dir(out) as tmp:                  # the whole folder appears at once, or not at all
            arrays = {"x": np.asarray(samples.x), "channels": np.stack([pipeline.wrap_angles(m.channels)
                                                                          for m in motions]),
                      "channel_names": np.array(motions[0].channel_names),
                      "feature_names": np.array(pipeline.feature_names),
                      "frame_rate": np.array(pipeline.frame_rate), "seed": np.array(args.seed)}
            if samples.states is not None:
                arrays["states"] = np.asarray(samples.states)
            if samples.theta is not None:
                arrays["transition_matrices"] = np.asarray(samples.theta.transition_matrix)
                arrays["means"] = np.asarray(samples.theta.means)
            names.append(atomic_savez(tmp / "samples.npz", arrays).name)
            if fmt == "amc":
                names.append(atomic_write_text(tmp / "skeleton.asf", format_asf(skeleton)).name)
                for i, m in enumerate(motions):
                    at_120 = m.resampled(CMU_FRAME_RATE)
                    at_120 = at_120.with_channels(pipeline.wrap_angles(at_120.channels))
                    text = format_amc(at_120, skeleton, asf_name="skeleton.asf")
                    names.append(atomic_write_text(tmp / f"sample_{i:03d}.amc", text).name)
            elif fmt == "bvh":
                for i, m in enumerate(motions):
                    m = m.with_channels(pipeline.wrap_angles(m.channels))
                    names.append(write_bvh(tmp / f"sample_{i:03d}.bvh", m, skeleton).name)
            if args.gif:
                from ..viz.animate import animate_motions

                names.append(animate_motions(motions[:4], tmp / "samples.gif", fps=pipeline.frame_rate).name)
    for name in names:
        print(out / name)
    return 0
