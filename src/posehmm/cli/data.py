"""``posehmm data ...``: inspect motion files (``info``); sibling modules add more (``download``)."""

from __future__ import annotations

from ._options import add_force, add_json, check_json_output, positive_float

import importlib
import importlib.util

# Optional modules that add subcommands to ``posehmm data`` (each has ``register(data_subparsers)``).
DATA_COMMAND_MODULES = ["posehmm.cli.data_download"]


def register(sub) -> None:
    p = sub.add_parser("data", help="inspect and fetch motion-capture files",
                       description="Motion-capture file tools: 'info' summarises a file.")
    data_sub = p.add_subparsers(dest="data_command", metavar="SUBCOMMAND", parser_class=type(p))
    p.set_defaults(func=lambda args: _no_subcommand(p))

    info = data_sub.add_parser("info", help="frames, channels, frame rate and duration of a motion file",
                               description="Summarise an AMC (with its ASF), BVH, CMU exp-map or MHAD marker file.")
    info.add_argument("file", metavar="FILE", help="motion file (.amc, .bvh, exp-map .txt, MHAD .txt)")
    info.add_argument("--asf", metavar="ASF", help="skeleton for an AMC file (default: NN.asf beside NN_MM.amc)")
    info.add_argument("--fps", "--frame-rate", dest="fps", type=positive_float, metavar="FPS",
                      help="override the file's frame rate (--frame-rate is an old spelling)")
    add_json(info, "the summary (default: text)")
    add_force(info)
    info.set_defaults(func=run_info)

    for name in DATA_COMMAND_MODULES:
        try:
            found = importlib.util.find_spec(name) is not None
        except ModuleNotFoundError:
            found = False
        if found:
            importlib.import_module(name).register(data_sub)


def _no_subcommand(parser) -> int:
    parser.print_help()
    return 2


def motion_summary(motion) -> dict:
    """JSON-ready summary of a :class:`~posehmm.data.motion.Motion`."""
    sk = motion.skeleton
    return {
        "path": motion.source,
        "format": motion.meta.get("format"),
        "num_frames": motion.num_frames,
        "num_channels": motion.num_channels,
        "frame_rate": motion.frame_rate,
        "duration": motion.duration,
        "channel_names": list(motion.channel_names),
        "skeleton": None if sk is None else {"kind": sk.kind, "num_joints": sk.num_joints,
                                             "joint_names": list(sk.joint_names)},
    }


def run_info(args) -> int:
    from ..data.io import read_motion
    from ._common import write_json

    check_json_output(args, [args.file, args.asf])
    motion = read_motion(args.file, asf=args.asf, frame_rate=args.fps)
    info = motion_summary(motion)
    if args.json is not None:
        write_json(args.json, info)
        if args.json == "-":
            return 0
    sk = info["skeleton"]
    print(f"file:        {info['path']}")
    print(f"format:      {info['format']}")
    print(f"frames:      {info['num_frames']}")
    print(f"channels:    {info['num_channels']}")
    print(f"frame rate:  {info['frame_rate']:.6g} fps")
    print(f"duration:    {info['duration']:.3f} s")
    skeleton = "none" if sk is None else f"{sk['kind']}, {sk['num_joints']} joints"
    print(f"skeleton:    {skeleton}")
    print("channel names:")
    names = info["channel_names"]
    for k in range(0, len(names), 8):
        print("  " + " ".join(names[k:k + 8]))
    return 0
