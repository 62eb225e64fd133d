"""``posehmm sample``: generate motion from a model file and write it as motion files.

AMC files carry no frame rate and are read at the CMU convention of 120 fps, so AMC samples are
resampled to 120 fps on write (``samples.npz`` keeps the model's own rate); BVH stores its frame
time and is written at the model's rate.

A request is bounded before anything heavy runs (:data:`MAX_NUM`, :data:`MAX_FRAMES`,
:data:`MAX_TOTAL_FRAMES`, :data:`MAX_FILE_FRAMES`, :data:`MAX_HELD_FRAMES`), and the HMM family
(``hmm``, ``hhmm-m``, ``hhmm-a``) is drawn and written chunk by chunk: the chunks of
:func:`posehmm.learn.generator.sample_chunks` (16 sequences, the last in the smallest bucket that
holds it), each drawn with ``model.sample(seed, num, frames, sequences=slice(...))``, so the
numbers are those of one ``model.sample(seed, num, frames)`` call while memory holds one chunk.
Each chunk's sequences are converted and written one at a time: ``samples.npz`` by
:class:`~posehmm.cli._npz_writer.NpzStreamWriter`, AMC/BVH text a block of frames at a time
(the same bytes as :func:`~posehmm.data.writers.format_amc` / ``write_bvh`` of the whole motion).
The baselines draw every sequence in one call (their random streams do not split into chunks),
so their requests are bounded more tightly (:data:`MAX_HELD_FRAMES`).
"""

from __future__ import annotations

from ._options import POLICY, add_force, add_quiet, bounded_type, check_output, int_between

MAX_NUM = 100_000
"""Most sequences one ``sample`` writes."""
MAX_FRAMES = 100_000
"""Most frames per sequence (55 minutes at 30 fps)."""
MAX_TOTAL_FRAMES = 12_000_000
"""Most frames in all (``--num`` times ``--frames``; :data:`MAX_NUM` sequences of the default 120
frames): bounds the time (~15 s per million frames with ``--format none`` on 2 cores, measured:
about 3 minutes at the bound) and the size of ``samples.npz`` (~0.9 KB a frame for 48 features of
62 channels: ~11 GB at the bound, on disk twice while it is assembled). Memory holds one chunk."""
MAX_FILE_FRAMES = 1_000_000
"""Most frames in all when AMC or BVH files are written: a frame of the model (four AMC frames at
120 fps) is ~5.7 KB of AMC text and ~0.55 ms to format on 2 cores (measured: 100 x 10000 frames took
9.3 minutes, 5.7 GB, 0.63 GB of memory); BVH takes about a fifth of that time."""
MAX_HELD_FRAMES = 200_000
"""Most frames in all for a baseline (crbm, erd, gpdm, tsbn), which draws every sequence at once
(its random stream does not split into chunks): 200 x 1000 frames took 7 to 15 s and 0.45 to 1.7 GB
(gpdm the most: its memory grows with its training frames too); a million took up to 46 s and 7.1 GB."""
GIF_MAX_FRAMES = 600
"""Frames of ``samples.gif`` at most (20 s at 30 fps); longer samples are subsampled evenly and
played at a lower frame rate, so the GIF stays real time. The animation holds every frame in memory:
4 panels cost ~0.13 s and ~2.7 MB a frame (measured; 4 x 3000 frames, unbounded, ran past 400 s and 6.8 GB)."""

_BLOCK_FRAMES = 4096
"""Frames of AMC/BVH text formatted at a time."""


def register(sub) -> None:
    p = sub.add_parser("sample", help="generate motion from a model file",
                       description="Draw theta ~ prior, then states, then frames; map back to channels with the "
                                   "stored pipeline; write DIR/samples.npz and one AMC (at 120 fps, the AMC "
                                   "convention) or BVH file per sequence in the training skeleton, optionally a "
                                   "GIF. Requests are bounded: --num <= "
                                   f"{MAX_NUM}, --frames <= {MAX_FRAMES}, and --num x --frames <= "
                                   f"{MAX_TOTAL_FRAMES} frames in all, <= {MAX_FILE_FRAMES} when AMC or BVH "
                                   f"files are written, <= {MAX_HELD_FRAMES} for a baseline (crbm, erd, gpdm, "
                                   "tsbn: they draw every sequence at once). Hidden Markov models are drawn and "
                                   "written 16 sequences at a time, with the numbers of one draw of them all. "
                                   + POLICY)
    p.add_argument("--model", required=True, help="model file written by 'posehmm fit'")
    from ..configs.fields import Bounds
    from ..configs.hmm import MAX_SEED

    p.add_argument("--num", default=4, **bounded_type(Bounds("int", 1, MAX_NUM)),
                   help=f"number of sequences, 1 to {MAX_NUM} (default 4)")
    p.add_argument("--frames", default=120, **bounded_type(Bounds("int", 1, MAX_FRAMES)),
                   help=f"frames per sequence at the model's frame rate, 1 to {MAX_FRAMES} (default 120)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--seed", type=int_between(0, MAX_SEED), default=0,
                   help=f"random seed, 0 to {MAX_SEED} (default 0)")
    p.add_argument("--format", default="auto", choices=("auto", "amc", "bvh", "none"),
                   help="motion files to write (default: the training data's format)")
    p.add_argument("--gif", action="store_true",
                   help=f"also write DIR/samples.gif (up to 4 sequences, at most {GIF_MAX_FRAMES} frames: "
                        "longer samples are subsampled evenly)")
    add_quiet(p)
    add_force(p)
    p.set_defaults(func=run_sample, x64=True)


def check_request(num: int, frames: int, fmt: str, *, held: bool = False) -> None:
    """Refuse a request past the bounds (:class:`~posehmm.errors.InvalidValueError`, naming ``--num``):
    ``fmt`` the motion files written (``"auto"`` is checked once the model says what it is),
    ``held`` for a model that draws every sequence at once (the baselines). Plain Python."""
    from ..errors import InvalidValueError

    total = int(num) * int(frames)
    bounds = [(MAX_TOTAL_FRAMES, "")]
    if fmt in ("amc", "bvh"):
        bounds.append((MAX_FILE_FRAMES, f" when {fmt.upper()} files are written (--format none writes "
                                        f"samples.npz alone, up to {MAX_TOTAL_FRAMES})"))
    if held:
        bounds.append((MAX_HELD_FRAMES, " for a baseline model, which draws every sequence at once"))
    for bound, why in bounds:
        if total > bound:
            raise InvalidValueError(f"--num x --frames must be <= {bound} frames in all{why}, got {num} x {frames} "
                                    f"= {total}; ask for fewer or shorter sequences")


def run_sample(args) -> int:
    from ..errors import InvalidValueError

    check_request(args.num, args.frames, args.format)            # before anything heavy is imported
    out = check_output("--out", args.out, suffixes=None, inputs=[args.model], force=args.force, folder=True)
    from .._files import atomic_dir, atomic_write_text
    from .._progress import progress_bar
    from ..data.io import skeleton_from_record
    from ..data.skeleton import AsfSkeleton, BvhSkeleton
    from ..data.writers import format_asf
    from ..learn.generator import sample_chunks
    from ..models.gaussian_hmm import GaussianHMM
    from ..models.hhmm import HHMM
    from ..models.io import load
    from ._common import Stages, pipeline_of
    from ._npz_writer import NpzStreamWriter

    steps = ["load model", "sample and write"] + (["gif"] if args.gif else [])
    with Stages("sample", steps, quiet=args.quiet) as stages:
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
        chunked = isinstance(model, (HHMM, GaussianHMM))     # their sample() draws any chunk alone
        check_request(args.num, args.frames, fmt, held=not chunked)
        stages.step("sample and write")
        chunks = sample_chunks(args.num) if chunked else [(0, args.num)]
        names, shown = [], []
        with atomic_dir(out) as tmp:                  # the whole folder appears at once, or not at all
            if fmt == "amc":
                names.append(atomic_write_text(tmp / "skeleton.asf", format_asf(skeleton)).name)
            with NpzStreamWriter(tmp / "samples.npz") as npz, \
                    progress_bar(total=args.num, desc="sample sequences", unit="seq",
                                 disable=args.quiet or len(chunks) == 1) as bar:      # over chunks of 16
                for start, stop in chunks:
                    samples = (model.sample(args.seed, args.num, args.frames, sequences=slice(start, stop)) if chunked
                               else model.sample(args.seed, args.num, args.frames))  # the draws of one call
                    _write_chunk(npz, samples, start, pipeline, skeleton, fmt, tmp, names, shown, args)
                    del samples
                    bar.update(stop - start)
            names.insert(0, "samples.npz")            # printed first, as always
            if args.gif:
                stages.step("gif")
                from ..viz.animate import animate_motions

                names.append(animate_motions(shown, tmp / "samples.gif", fps=pipeline.frame_rate,
                                             max_frames=GIF_MAX_FRAMES).name)
    for name in names:
        print(out / name)
    return 0


def _write_chunk(npz, samples, start, pipeline, skeleton, fmt, tmp, names, shown, args) -> None:
    """Write the sequences ``start, start + 1, ...`` of ``samples`` (one chunk): their rows of
    ``samples.npz`` and their motion files, one sequence at a time; keep the first 4 for the GIF."""
    import numpy as np

    x = np.asarray(samples.x)
    npz.append("x", x)
    for i in range(x.shape[0]):
        n = start + i
        m = pipeline.inverse(x[i], skeleton=skeleton, source=f"sample_{n:03d}", wrap=False)
        npz.append("channels", pipeline.wrap_angles(m.channels)[None])
        if n == 0:                                    # the members in the order numpy.savez wrote them
            npz.add("channel_names", np.array(m.channel_names))
            npz.add("feature_names", np.array(pipeline.feature_names))
            npz.add("frame_rate", np.array(pipeline.frame_rate))
            npz.add("seed", np.array(args.seed))
        if fmt == "amc":
            names.append(_write_amc(tmp / f"sample_{n:03d}.amc", m, pipeline, skeleton).name)
        elif fmt == "bvh":
            names.append(_write_bvh(tmp / f"sample_{n:03d}.bvh", m.with_channels(pipeline.wrap_angles(m.channels)),
                                    skeleton).name)
        if args.gif and len(shown) < 4:
            shown.append(m)
    if samples.states is not None:
        npz.append("states", np.asarray(samples.states))
    if samples.theta is not None:
        npz.append("transition_matrices", np.asarray(samples.theta.transition_matrix))
        npz.append("means", np.asarray(samples.theta.means))


def _write_text(path, pieces):
    """Write the strings ``pieces`` to ``path`` (UTF-8, ``\\n`` line ends, as ``atomic_write_text``),
    flushed and ``fsync``-ed; the folder it is in is the temporary one ``atomic_dir`` renames."""
    import os
    from pathlib import Path

    with open(path, "w", encoding="utf-8", newline="\n") as f:
        for piece in pieces:
            f.write(piece)
        f.flush()
        os.fsync(f.fileno())
    return Path(path)


def _write_amc(path, motion, pipeline, skeleton):
    """``motion`` (model rate, unwrapped) as an AMC file at 120 fps: the text of
    :func:`~posehmm.data.writers.format_amc` of the whole motion, formatted a block of frames at a time."""
    from ..data.asf_amc import CMU_FRAME_RATE
    from ..data.writers import format_amc

    at_120 = motion.resampled(CMU_FRAME_RATE)
    at_120 = at_120.with_channels(pipeline.wrap_angles(at_120.channels))
    first = int(at_120.meta.get("first_frame", 1))

    def pieces():
        for lo in range(0, at_120.num_frames, _BLOCK_FRAMES):
            block = at_120.with_channels(at_120.channels[lo:lo + _BLOCK_FRAMES],
                                         meta={**at_120.meta, "first_frame": first + lo})
            text = format_amc(block, skeleton, asf_name="skeleton.asf")
            yield text if lo == 0 else text.split("\n", 3)[3]        # later blocks: no 3-line header

    return _write_text(path, pieces())


def _write_bvh(path, motion, skeleton):
    """``motion`` (wrapped) as a BVH file: the text of :func:`~posehmm.data.writers.write_bvh`,
    formatted a block of frames at a time (an ASF motion is converted with ``asf_to_bvh`` first)."""
    from ..data.skeleton import AsfSkeleton
    from ..data.writers import asf_to_bvh, format_bvh

    if isinstance(skeleton, AsfSkeleton):
        motion = asf_to_bvh(motion, skeleton)
        skeleton = motion.skeleton
    one = format_bvh(motion.with_channels(motion.channels[:1]), skeleton).split("\n")
    head = len(one) - 2                                   # lines before the frames: ..., Frames: 1, Frame Time
    if one[head - 2] != "Frames: 1":                      # not the layout assumed: the whole text at once
        return _write_text(path, [format_bvh(motion, skeleton)])

    def pieces():
        yield "\n".join(one[:head - 2] + [f"Frames: {motion.num_frames}", one[head - 1]]) + "\n"
        for lo in range(0, motion.num_frames, _BLOCK_FRAMES):
            text = format_bvh(motion.with_channels(motion.channels[lo:lo + _BLOCK_FRAMES]), skeleton)
            yield text.split("\n", head)[head]

    return _write_text(path, pieces())
