"""``posehmm view``: one self-contained HTML page that plays motion files, model samples and
reconstructions side by side (:mod:`posehmm.viz.viewer`)."""

from __future__ import annotations

from pathlib import Path

from ._common import DEMO
from ._options import POLICY, add_force, add_quiet, check_output, int_between, seed_type

PARTS = ("left_leg", "right_leg", "left_arm", "right_arm", "torso", "head")
MODEL_SUFFIX = ".npz"


def register(sub) -> None:
    v = sub.add_parser(
        "view", help="write an interactive HTML viewer of motion files, model samples and reconstructions",
        description="Write one self-contained HTML page (no network, no WebGL needed) that plays every "
                    "INPUT side by side in 3-D: motion files (.amc, .bvh, exp-map .txt; 'demo' = the embedded "
                    "synthetic data) as they are, model files (.npz from 'posehmm fit') by --num samples each, "
                    "and, with --hide, the reconstruction of each motion file by the (one) model, the imputed "
                    "part in orange over the grey truth. Drag to orbit, scroll to zoom; play/pause, frame "
                    "slider, speed; channel traces under each figure. " + POLICY)
    v.add_argument("inputs", nargs="+", metavar="FILES_OR_MODEL", help="motion files and/or model files (.npz)")
    v.add_argument("--out", required=True, metavar="PAGE.html", help="the page to write (.html)")
    v.add_argument("--asf", help="ASF skeleton for AMC files (default: NN.asf beside each file)")
    v.add_argument("--num", type=int_between(1, 32), default=3, help="samples per model, 1 to 32 (default 3)")
    v.add_argument("--frames", type=int_between(2, 100_000), default=120,
                   help="frames per sample, at the model's rate, 2 to 100000 (default 120)")
    v.add_argument("--seed", type=seed_type, default=0, help="random seed of the samples, 0 to 2**63 - 1 (default 0)")
    v.add_argument("--hide", choices=PARTS, default=None,
                   help="with one model and motion files: hide this body part in each file's first window, impute "
                        "it with the model and show the reconstruction")
    v.add_argument("--hide-frames", default="first-half", choices=("first-half", "all"),
                   help="with --hide: which frames of the window are hidden (default first-half)")
    v.add_argument("--max-frames", type=int_between(2, 100_000), default=2000,
                   help="frames per panel kept for display; longer motion is decimated for display only "
                        "(default 2000)")
    v.add_argument("--title", default=None, help="page title (default: the inputs)")
    v.add_argument("--open", action="store_true", help="open the page in the default web browser")
    add_quiet(v)
    add_force(v)
    v.set_defaults(func=run, x64=True)


def _split(inputs) -> tuple[list[str], list[str]]:
    models = [f for f in inputs if Path(f).suffix.lower() == MODEL_SUFFIX]
    files = [f for f in inputs if Path(f).suffix.lower() != MODEL_SUFFIX]
    return files, models


def run(args) -> int:
    from ..errors import InvalidValueError

    files, models = _split(args.inputs)
    out = check_output("--out", args.out, suffixes=(".html", ".htm"), inputs=[*args.inputs, args.asf],
                       force=args.force)
    if args.hide and (len(models) != 1 or not files):
        raise InvalidValueError("--hide needs exactly one model file and at least one motion file")
    import numpy as np

    from ..data.io import skeleton_from_record
    from ..experiments.protocol import reconstruct_hidden
    from ..viz.viewer import CMU_ACKNOWLEDGEMENT, motion_panel, reconstruction_panel, write_viewer
    from ._common import Stages, load_model, load_motions

    steps = (["read files"] if files else []) + (["sample"] if models and not args.hide else []) \
        + (["reconstruct"] if args.hide else []) + ["write"]
    panels = []
    with Stages("view", steps, quiet=args.quiet) as stages:
        motions = []
        if files:
            stages.step("read files")
            motions = load_motions(files, args.asf)
            if files == [DEMO]:
                motions = motions[:2]
            for m in motions:
                panels.append(motion_panel(m, f"real: {Path(str(m.source)).name}"))
        loaded = [(path, *load_model(path)) for path in models]
        if models and not args.hide:
            stages.step("sample")
            for path, model, pipeline in loaded:
                skeleton = skeleton_from_record((model.data_info or {}).get("skeleton"))
                if skeleton is None:
                    raise InvalidValueError(f"{path} stores no training skeleton, so its samples cannot be drawn")
                samples = model.sample(args.seed, args.num, args.frames)
                for i, x in enumerate(samples.x):
                    m = pipeline.inverse(np.asarray(x), skeleton=skeleton, source=f"{Path(path).name} sample {i + 1}")
                    panels.append(motion_panel(m, f"{model.kind} sample {i + 1} ({Path(path).name})"))
        if args.hide:
            stages.step("reconstruct")
            path, model, pipeline = loaded[0]
            skeleton = skeleton_from_record((model.data_info or {}).get("skeleton"))
            if skeleton is None:
                raise InvalidValueError(f"{path} stores no training skeleton, so its reconstructions cannot be drawn")
            idx = pipeline.channel_groups().get(args.hide, [])
            if not idx:
                raise InvalidValueError(f"--hide {args.hide}: the model's channels include no {args.hide} joint")
            real = panels
            panels = []
            for m, real_panel in zip(motions, real):
                windows = pipeline.transform_many([m])
                if not windows:
                    raise InvalidValueError(f"{m.source}: shorter than the model's window")
                true, imputed, hidden = reconstruct_hidden(model, windows[:1], idx, frames=args.hide_frames)[0]
                rows = np.flatnonzero(hidden.any(axis=1))
                truth_m = pipeline.inverse(true, skeleton=skeleton, source="truth")
                imputed_m = pipeline.inverse(imputed, skeleton=skeleton, source="imputed")
                names = [pipeline.channel_names[pipeline.kept[i % pipeline.dim]] for i in idx]
                joints = {n.rsplit("_", 1)[0] for n in names}
                channels = list(dict.fromkeys(n for n in names))
                panels.append(reconstruction_panel(
                    truth_m, imputed_m, joints, (int(rows[0]), int(rows[-1])),
                    f"{model.kind} reconstruction of {args.hide} ({Path(str(m.source)).name})", skeleton=skeleton,
                    channels=channels))
        stages.step("write")
        title = args.title or "posehmm: " + ", ".join(Path(f).name for f in args.inputs)
        trained_on = [str(f) for _, model, _ in loaded for f in ((model.data_info or {}).get("files") or [])]
        cmu = any("cmu" in f.lower() or Path(f).suffix.lower() in (".amc", ".asf") for f in [*files, *trained_on])
        write_viewer(panels, out, title=title, max_frames=args.max_frames,
                     acknowledgement=CMU_ACKNOWLEDGEMENT if cmu else None)
    from .._files import commit_outputs, staged

    print(f"wrote {out} ({len(panels)} panel{'s' * (len(panels) != 1)}, {staged(out).stat().st_size / 1e6:.1f} MB)")
    if args.open:
        import webbrowser

        commit_outputs()
        webbrowser.open(out.resolve().as_uri())
    return 0
