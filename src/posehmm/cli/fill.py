"""``posehmm fill``: repair gaps in a motion file with a model (or by interpolation) and write it back."""

from __future__ import annotations

from pathlib import Path

from ._options import POLICY, add_force, add_json, add_quiet, check_json_output, check_output, int_between, seed_type

MAX_DRAWS = 100
"""Most posterior draws one command writes (each is a whole file)."""
MAX_GAPS = 1000
"""Most ``--gap`` options."""


def register(sub) -> None:
    p = sub.add_parser(
        "fill", help="repair gaps in an AMC or BVH file with a model, or by linear / spline interpolation",
        description="Read IN (an AMC with its ASF, or a BVH), treat the --gap spans and every NaN value as "
                    "missing, fill them and write OUT in the same format, skeleton and frame rate. Only the "
                    "missing entries change: every observed value is written back as read. With --method model "
                    "(the default) the model imputes at its own frame rate through its stored preprocessing; "
                    "the filled span is brought to the file's rate by a spline through the observed frames, and "
                    "channels the model does not carry (heading, root translation, channels its preprocessing "
                    "dropped) are filled by spline (the JSON lists them). " + POLICY)
    p.add_argument("input", metavar="IN", help="the take to repair (.amc or .bvh)")
    p.add_argument("--gap", action="append", default=[], metavar="PART:START:END",
                   help="missing span: PART is a body part (left_leg, right_leg, left_arm, right_arm, torso, head), "
                        "a joint of the skeleton (e.g. lfemur) or 'all'; START and END are seconds of the file "
                        "(AMC at 120 fps, BVH from its frame time); repeat for more gaps; they may overlap and "
                        "touch either end of the take")
    p.add_argument("--out", required=True, metavar="OUT", help="the repaired file (same format as IN)")
    p.add_argument("--model", metavar="MODEL.npz", help="model file written by 'posehmm fit' (needed by --method model)")
    p.add_argument("--method", default="model", choices=("model", "linear", "spline"),
                   help="what fills the gaps: the model (default), or per-channel linear or cubic-spline "
                        "interpolation in time (the nearest observed value is held past either end)")
    p.add_argument("--asf", help="ASF skeleton for an AMC file (default: NN.asf beside it)")
    p.add_argument("--blend", type=float, default=None, metavar="SECONDS",
                   help="with --method model: gaps of at most this many seconds keep the spline fill "
                        "(default 0: the model fills every gap)")
    p.add_argument("--draws", type=int_between(0, MAX_DRAWS), default=0, metavar="K",
                   help=f"also write K (up to {MAX_DRAWS}) posterior draws of the filled spans, as OUT with .drawN "
                        "before the extension (hmm, hhmm-m, hhmm-a)")
    p.add_argument("--seed", type=seed_type, default=0, help="random seed of the draws (default 0)")
    p.add_argument("--plot", metavar="FIG", help="also draw the filled channels of the first four gaps (the six that "
                                                "vary most in each; without --gap, the first four runs of NaN), the "
                                                "gap shaded and (with a model) the ±2 std posterior band "
                                                "(.png/.pdf/.svg)")
    p.add_argument("--view", metavar="PAGE.html", help="also write an HTML viewer of the repaired take, the "
                                                      "filled joints in orange over the input in grey")
    add_json(p, "per-gap figures (frames, channels, seam velocity; with a model the per-frame posterior standard "
                "deviation of the filled channels)")
    add_quiet(p)
    add_force(p)
    p.set_defaults(func=run, x64=True)


def _draw_path(out: Path, n: int) -> Path:
    return out.with_name(f"{out.stem}.draw{n}{out.suffix}")


def run(args) -> int:
    from ..errors import InvalidValueError

    src = Path(args.input)
    fmt = src.suffix.lower()
    if fmt not in (".amc", ".bvh"):
        raise InvalidValueError(f"{src}: fill reads AMC and BVH files (got {src.suffix or 'no extension'!r})")
    if args.method == "model" and not args.model:
        raise InvalidValueError("--method model needs --model MODEL.npz (or choose --method linear or spline)")
    if args.method != "model" and args.draws:
        raise InvalidValueError(f"--draws needs --method model (--method {args.method} has no posterior)")
    if args.method != "model" and args.blend is not None:
        raise InvalidValueError("--blend blends the model with the spline; it needs --method model")
    if args.blend is not None and not (0 <= args.blend <= 1e6):
        raise InvalidValueError(f"--blend must be 0 to 1e6 seconds, got {args.blend}")
    if len(args.gap) > MAX_GAPS:
        raise InvalidValueError(f"at most {MAX_GAPS} --gap options, got {len(args.gap)}")
    from ..fill import parse_gap

    gaps = [parse_gap(g) for g in args.gap]
    inputs = [args.input, args.asf, args.model]
    out = check_output("--out", args.out, suffixes=(fmt,), inputs=inputs, force=args.force,
                       hint=f"; OUT has IN's format ({fmt})")
    draw_paths = [check_output("--out", _draw_path(out, i + 1), suffixes=(fmt,), inputs=inputs, force=args.force)
                  for i in range(args.draws)]
    outputs = [out, *draw_paths]
    for flag, path, suffixes in (("--plot", args.plot, (".png", ".pdf", ".svg")), ("--view", args.view, (".html", ".htm"))):
        if path is not None:
            if any(Path(path).resolve() == Path(o).resolve() for o in outputs):
                raise InvalidValueError(f"{flag} {path} is also another output")
            check_output(flag, path, suffixes=suffixes, inputs=inputs, force=args.force)
            outputs.append(Path(path))
    check_json_output(args, inputs + [str(o) for o in outputs])

    from ._common import Stages, load_model

    steps = (["load model"] if args.method == "model" else []) + ["read file", "fill", "write"] + \
        (["draw"] if args.plot or args.view else [])
    with Stages("fill", steps, args.quiet) as stages:
        model = pipeline = None
        if args.method == "model":
            stages.step("load model")
            model, pipeline = load_model(args.model)
        stages.step("read file")
        from ..data.io import read_motion

        motion = read_motion(src, asf=args.asf, allow_missing=True)
        from ..fill import fill, missing_mask

        miss = missing_mask(motion, gaps)
        if not miss.any():
            raise InvalidValueError(f"{src}: nothing is missing (no --gap given and no NaN value in the file); "
                                    f"give --gap PART:START:END")
        stages.step("fill")
        res = fill(motion, miss, method=args.method, model=model, pipeline=pipeline, draws=args.draws,
                   key=args.seed, blend=args.blend)
        stages.step("write")
        _write(out, res.motion, motion, fmt)
        for path, d in zip(draw_paths, res.draws):
            _write(path, d, motion, fmt)
        if args.plot or args.view:
            stages.step("draw")
            _pictures(args, motion, res, gaps)
    summary = _summary(args, motion, res, gaps, out, draw_paths)
    from ._common import report

    n_nan = int(motion.meta.get("missing", 0))
    report(args.json, summary, f"filled {int(res.missing.sum())} values ({len(gaps)} gap{'s' * (len(gaps) != 1)}"
                               f"{f', {n_nan} NaN' if n_nan else ''}) by {res.method} -> {out}"
                               + (f" (+{len(draw_paths)} draws)" if draw_paths else ""))
    return 0


def _write(path: Path, filled, original, fmt: str) -> None:
    from .._files import atomic_write_text
    from ..data.writers import format_amc, write_bvh

    if fmt == ".amc":       # the AMC alone; its header names the input's skeleton file
        asf = original.meta.get("asf")
        name = Path(asf).name if asf else f"{Path(str(original.source)).stem.split('_')[0]}.asf"
        atomic_write_text(path, format_amc(filled, original.skeleton, asf_name=name))
    else:
        write_bvh(path, filled, original.skeleton)


def _gap_report(motion, res, gap) -> dict:
    import numpy as np

    from ..data.stages import euler_mask
    from ..fill import gap_channels, gap_frames

    rows = gap_frames(gap, motion.num_frames, motion.frame_rate, motion.source)
    cols = gap_channels(motion.channel_names, gap.part)
    x = np.asarray(res.motion.channels, np.float64)
    item = {"gap": str(gap), "part": gap.part, "start": gap.start, "end": gap.end,
            "first_frame": rows.start, "last_frame": rows.stop - 1, "frames": rows.stop - rows.start,
            "channels": [motion.channel_names[c] for c in cols],
            "seam_velocity_ratio": seam_ratio(x, rows, cols, euler_mask(motion.channel_names))}
    if res.std is not None:
        s = res.std[rows][:, cols]
        item["posterior_std"] = np.round(s, 6).tolist()
        item["posterior_std_mean"] = float(s.mean())
    return item


def seam_ratio(x, rows: slice, cols, euler=None) -> float | None:
    """``||x[s] - x[s-1]|| / mean_i ||x[s-i] - x[s-i-1]||`` (``i`` = 1..3, the observed velocities before the
    gap), and the same at its end; the larger of the two sides that exist, over the gap's channels ``cols``
    (None when neither side has three observed frames of context). ``euler`` ``(C,)`` bool: those channels'
    differences are taken modulo 360 degrees (a take may wrap its angles)."""
    import numpy as np

    x = np.asarray(x)[:, cols]
    wrap = np.zeros(x.shape[1], bool) if euler is None else np.asarray(euler, bool)[cols]

    def step(t):                        # x[t] - x[t - 1]
        d = x[t] - x[t - 1]
        return np.where(wrap, (d + 180.0) % 360.0 - 180.0, d)

    out = []
    a, b = rows.start, rows.stop
    if a >= 4:
        near = np.mean([np.linalg.norm(step(a - i)) for i in range(1, 4)])
        out.append(np.linalg.norm(step(a)) / max(near, 1e-12))
    if b + 3 < x.shape[0]:
        near = np.mean([np.linalg.norm(step(b + i + 1)) for i in range(3)])
        out.append(np.linalg.norm(step(b)) / max(near, 1e-12))
    return float(max(out)) if out else None


def _summary(args, motion, res, gaps, out, draws) -> dict:
    return {"input": str(args.input), "output": str(out), "draws": [str(d) for d in draws], "method": res.method,
            "model": args.model, "model_rate": res.model_rate, "frame_rate": motion.frame_rate,
            "frames": motion.num_frames, "filled_values": int(res.missing.sum()),
            "nan_values": int(motion.meta.get("missing", 0)), "interpolated_channels": list(res.interpolated),
            "gaps": [_gap_report(motion, res, g) for g in gaps]}


def _pictures(args, motion, res, gaps) -> None:
    import numpy as np

    from ..errors import InvalidValueError
    from ..fill import gap_channels, gap_frames, gap_runs

    spans = [(gap_frames(g, motion.num_frames, motion.frame_rate).start,
              gap_frames(g, motion.num_frames, motion.frame_rate).stop, gap_channels(motion.channel_names, g.part))
             for g in gaps]
    if not spans:       # only NaN values: one span per run of frames with a missing entry
        spans = [(a, b, list(np.flatnonzero(res.missing[a:b].any(axis=0))))
                 for a, b in gap_runs(res.missing.any(axis=1))]
    if not spans:
        raise InvalidValueError(f"{motion.source}: nothing was missing, so there is nothing to draw")
    original = np.asarray(motion.channels, np.float64)
    filled = np.asarray(res.motion.channels, np.float64)
    if args.plot:
        from ..viz.reconstruction import plot_reconstruction

        triplets, stds, titles = [], [], []
        pad = int(round(0.5 * motion.frame_rate))
        for a, b, cols in spans[:4]:
            lo, hi = max(0, a - pad), min(motion.num_frames, b + pad)
            hidden = np.zeros((hi - lo, motion.num_channels), bool)
            hidden[:, cols] = res.missing[lo:hi][:, cols]
            triplets.append((original[lo:hi], filled[lo:hi], hidden))     # the input: NaN where it has none
            stds.append(None if res.std is None else res.std[lo:hi])
            titles.append(f"frames {a}-{b - 1}")
        plot_reconstruction(triplets, args.plot, stds=None if res.std is None else stds,
                            channel_names=motion.channel_names, frame_rate=motion.frame_rate, titles=titles,
                            per_row=True)
    if args.view:
        from ..viz.viewer import CMU_ACKNOWLEDGEMENT, motion_panel, reconstruction_panel, write_viewer

        ghost = motion.with_channels(np.where(np.isnan(original), filled, original))
        cols = sorted({c for _, _, cs in spans for c in cs})
        names = [motion.channel_names[c] for c in cols]
        joints = {n.rsplit("_", 1)[0] for n in names}
        first, last = min(a for a, _, _ in spans), max(b for _, b, _ in spans) - 1
        panels = [reconstruction_panel(ghost, res.motion, joints, (first, last),
                                       f"{res.method} fill of {Path(str(motion.source)).name}",
                                       skeleton=motion.skeleton, channels=names),
                  motion_panel(ghost, f"input: {Path(str(motion.source)).name}")]
        cmu = Path(str(motion.source)).suffix.lower() == ".amc" or "cmu" in str(motion.source).lower()
        write_viewer(panels, args.view, title=f"posehmm fill: {Path(str(motion.source)).name}",
                     acknowledgement=CMU_ACKNOWLEDGEMENT if cmu else None)
