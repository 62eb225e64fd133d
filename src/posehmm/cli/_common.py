"""What several commands share: reading motion files, opening a model with its pipeline, writing JSON.

Imports of JAX and the model code stay inside the functions, so ``posehmm --help`` stays fast.
"""

from __future__ import annotations

DEMO = "demo"
"""The ``FILES`` word for the embedded synthetic walking data."""


def load_motions(files, asf=None):
    """Motions from ``files`` (``["demo"]`` = the embedded synthetic walking data)."""
    from ..data.io import read_motion
    from ..errors import InvalidValueError

    if list(files) == [DEMO]:
        from ..datasets import demo_dataset

        return demo_dataset()
    if DEMO in files:
        raise InvalidValueError("'demo' cannot be mixed with motion files")
    return [read_motion(f, asf=asf) for f in files]


def load_model(path):
    """``(model, pipeline)``: a model file and its stored preprocessing pipeline (see :func:`pipeline_of`)."""
    from ..models.io import load

    model = load(path)
    return model, pipeline_of(model, path)


def pipeline_of(model, path):
    """The preprocessing pipeline stored with ``model`` (read from ``path``), checked against the model."""
    from ..data.preprocess import Pipeline
    from ..errors import ModelFileError

    if not model.preprocessing:
        raise ModelFileError(f"{path} stores no preprocessing pipeline; it cannot read raw mocap files")
    pipeline = Pipeline.from_dict(model.preprocessing, where=str(path))
    if pipeline.feature_dim != model.emission_dim:
        raise ModelFileError(f"{path}: its pipeline gives {pipeline.feature_dim} features but the model "
                             f"has emission_dim={model.emission_dim}")
    return pipeline


def model_sequences(files, asf, pipeline) -> tuple[list[str], list]:
    """``(sources, sequences)``: every model-space window of ``files`` and the file it came from."""
    from ..errors import InvalidValueError

    if not files:
        raise InvalidValueError("no input files given")
    sources, seqs = [], []
    for m in load_motions(files, asf):
        for s in pipeline.transform_many([m]):
            sources.append(str(m.source))
            seqs.append(s)
    if not seqs:
        window = pipeline.config.window
        raise InvalidValueError("preprocessing left no sequence" + (f" of {window} frames" if window else ""))
    return sources, seqs


def write_json(path: str, obj) -> None:
    """``obj`` as JSON to the file ``path`` (atomically), or to stdout for ``-``."""
    import json
    import os
    import sys

    from .._files import atomic_write_text
    from ..errors import InvalidValueError
    from ..experiments.protocol import json_safe

    text = json.dumps(json_safe(obj), indent=1, allow_nan=False) + "\n"
    if path == "-":
        sys.stdout.write(text)
        return
    if os.path.isdir(path):
        raise InvalidValueError(f"--json {path} is a directory; give a file name")
    atomic_write_text(path, text)
