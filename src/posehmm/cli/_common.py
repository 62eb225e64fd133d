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
    """``obj`` as JSON: one line on stdout for ``-``, else an indented file written atomically
    (the path was checked against the output policy when the command started)."""
    import json
    import sys

    from .._files import atomic_write_text
    from ..experiments.protocol import json_safe

    if path == "-":
        sys.stdout.write(json.dumps(json_safe(obj), allow_nan=False) + "\n")
        return
    atomic_write_text(path, json.dumps(json_safe(obj), indent=1, allow_nan=False) + "\n")


def report(json_out, result: dict, summary: str, details=()) -> None:
    """A command's result: JSON per ``--json [OUT]`` (on stdout, or a file), and the text ``summary``
    line (plus ``details`` lines when no JSON was asked for) unless the JSON went to stdout."""
    if json_out is not None:
        write_json(json_out, result)
    if json_out == "-":
        return
    print(summary + (f" -> {json_out}" if json_out else ""))
    if json_out is None:
        for line in details:
            print(line)


class Stages:
    """A progress bar on stderr over a command's named steps (reading files, compiling, scoring...),
    so no step of more than a moment runs silently; ``quiet`` turns it off."""

    def __init__(self, desc: str, names, quiet: bool = False):
        from .._progress import progress_bar

        self.names = list(names)
        self.bar = progress_bar(total=len(self.names), desc=desc, unit="steps", disable=quiet,
                                bar_format="{desc}: {n_fmt}/{total_fmt} {postfix} [{elapsed}]")

    def __enter__(self):
        return self

    def step(self, name: str) -> None:
        """Mark the start of step ``name`` (one of ``names``)."""
        done = self.names.index(name)
        self.bar.update(done - self.bar.n)
        self.bar.set_postfix_str(name)

    def __exit__(self, *exc):
        if exc[0] is None:
            self.bar.update(len(self.names) - self.bar.n)
            self.bar.set_postfix_str("done")
        self.bar.close()
        return False
