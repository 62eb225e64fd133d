"""``posehmm animate``: stick-figure animation of motion files (GIF, MP4 or a PNG strip)."""

from __future__ import annotations

from ._options import POLICY, add_force, add_quiet, check_output, int_at_least, int_between, positive_float


def register(sub) -> None:
    p = sub.add_parser(
        "animate", help="animate motion files as stick figures (.gif, .mp4 or a .png strip)",
        description="Draw a stick figure from forward kinematics for each FILE (AMC with its ASF, BVH; "
                    "MHAD marker files as points), side by side on fixed axes. OUT.gif uses Pillow, "
                    "OUT.mp4 needs ffmpeg, OUT.png is a strip of key frames. " + POLICY)
    p.add_argument("files", nargs="+", metavar="FILE", help="motion files (.amc, .bvh, MHAD marker .txt)")
    p.add_argument("--asf", metavar="ASF", help="skeleton for AMC files (default: NN.asf beside NN_MM.amc)")
    p.add_argument("--out", required=True, metavar="OUT", help="output .gif, .mp4 or .png")
    p.add_argument("--fps", type=positive_float, default=30.0, help="output frame rate; motion is subsampled (default 30)")
    p.add_argument("--max-frames", type=int_at_least(1), default=None, metavar="N",
                   help="at most N output frames (longer clips are subsampled evenly)")
    p.add_argument("--key-frames", type=int_at_least(1), default=6, metavar="K", help="frames in a .png strip (default 6)")
    p.add_argument("--follow", action="store_true", help="keep the root centred instead of fixed world axes")
    p.add_argument("--dpi", type=int_between(20, 1200), default=72, help="resolution, 20 to 1200 (default 72)")
    add_quiet(p)
    add_force(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..viz.animate import FORMATS, animate_motions

    out = check_output("--out", args.out, suffixes=FORMATS, inputs=[*args.files, args.asf], force=args.force)
    from ..data.io import read_motion

    motions = []
    for f in args.files:
        is_amc = f.lower().endswith(".amc")
        motions.append(read_motion(f, args.asf if is_amc else None))
    path = animate_motions(motions, out, fps=args.fps, max_frames=args.max_frames, key_frames=args.key_frames,
                           follow=args.follow, dpi=args.dpi, progress=not args.quiet)
    print(path)
    return 0
