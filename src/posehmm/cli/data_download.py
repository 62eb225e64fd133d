"""``posehmm data download``: fetch CMU ASF/AMC files (resumable, size-checked)."""

from __future__ import annotations

from ._options import add_quiet


def register(data_sub) -> None:
    """Add the ``download`` subcommand to the ``posehmm data`` subparsers."""
    p = data_sub.add_parser(
        "download", help="download CMU mocap ASF/AMC files (needs internet)",
        description="Download per-trial CMU ASF/AMC files into DEST/NN/ (the layout posehmm.datasets "
                    "searches). Interrupted downloads resume from their .part file; every file is "
                    "checked against the server's Content-Length and renamed into place atomically.")
    p.add_argument("dataset", choices=["cmu"], help="dataset to fetch (only 'cmu')")
    p.add_argument("--subjects", nargs="+", type=int, required=True, metavar="N", help="CMU subject numbers, e.g. 35")
    p.add_argument("--trials", nargs="+", type=int, metavar="M",
                   help="trial numbers (default: the trials of the built-in action table for the subject)")
    p.add_argument("--dest", required=True, metavar="DIR", help="destination folder")
    p.add_argument("--base-url", default=None, metavar="URL",
                   help="site root holding NN/NN.asf and NN/NN_MM.amc (default http://mocap.cs.cmu.edu/subjects)")
    add_quiet(p)
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="network timeout in seconds (default 60)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..data.download import CMU_BASE_URL, download_cmu

    paths = download_cmu(args.subjects, args.trials, args.dest, base_url=args.base_url or CMU_BASE_URL,
                         progress=not args.quiet, timeout=args.timeout)
    for p in paths:
        print(p)
    return 0
