"""The protocol every model kind implements, and the records its methods return.

Every model (:class:`~posehmm.models.gaussian_hmm.GaussianHMM`, :class:`~posehmm.models.hhmm.HHMM`,
:class:`~posehmm.models.hhmm.AdversarialHHMM` and the :mod:`posehmm.baselines`) is a
:class:`MotionModel`: ``fit``, ``score``, ``sample``, ``reconstruct``, ``save``/``load``, plus two
file-format hooks, ``to_file`` and ``from_file``, through which :mod:`posehmm.models.io` reads and
writes it. Class attributes say what a kind can do (``hierarchical``, ``has_likelihood``), so
callers never probe with ``hasattr``. A kind is registered with :func:`posehmm.registry.register_kind`.
"""

from __future__ import annotations

import contextlib
from typing import Any, ClassVar, NamedTuple

import jax
import numpy as np

from .._deprecation import moved
from .._progress import progress_bar
from ..errors import InvalidValueError
from ..params import SequenceParams

__all__ = ["MotionModel", "FitInfo", "Score", "Samples", "iteration_bar", "make_score"]


class FitInfo(NamedTuple):
    """What a ``fit`` did.

    Attributes:
        method: ``"hhmm-m"``, ``"hmm"``, ...
        objective: the objective after every iteration (eq. 18 for HHMM-M, maximised; the
            log-likelihood before each update for Baum-Welch; for a baseline its training loss per
            epoch or step, minimised).
        num_iterations: outer iterations.
        converged: stopped on the tolerance rather than the iteration limit.
        seconds: wall time, compilation included.
        details: the learner's own info record (:class:`~posehmm.learn.empirical_bayes.EBInfo`, ...;
            a dict of notes for a baseline; not stored in model files).
    """

    method: str
    objective: np.ndarray
    num_iterations: int
    converged: bool
    seconds: float
    details: Any = None

    def summary(self) -> dict:
        """JSON-ready dictionary (no ``details``)."""
        obj = [float(v) for v in np.asarray(self.objective)]
        return {"method": self.method, "objective": obj[-1] if obj else None, "objective_trace": obj,
                "iterations": int(self.num_iterations), "converged": bool(self.converged),
                "seconds": float(self.seconds)}


class Score(NamedTuple):
    """Held-out log-likelihood of a set of sequences.

    Attributes:
        per_frame_log_likelihood: mean over sequences of :math:`\\log P(X_n) / T_n`.
        per_sequence: ``(N,)`` :math:`\\log P(X_n) / T_n` (normalised by frames, not by ``T D``).
        log_likelihood: ``(N,)`` :math:`\\log P(X_n)`.
        num_frames: ``(N,)`` :math:`T_n`.
    """

    per_frame_log_likelihood: float
    per_sequence: np.ndarray
    log_likelihood: np.ndarray
    num_frames: np.ndarray

    def to_dict(self) -> dict:
        return {"per_frame_log_likelihood": float(self.per_frame_log_likelihood),
                "per_sequence": [float(v) for v in self.per_sequence],
                "log_likelihood": [float(v) for v in self.log_likelihood],
                "num_frames": [int(v) for v in self.num_frames]}


class Samples(NamedTuple):
    """Generated sequences.

    Attributes:
        x: ``(N, T, D)`` frames. states: ``(N, T)`` int32 hidden states (NumPy arrays; None for
            models without discrete states, the baselines).
        theta: the per-sequence :class:`SequenceParams` they were drawn with (``(N, Q, Q)``,
            ``(N, Q, D)``; None for the baselines).
    """

    x: jax.Array
    states: jax.Array | None
    theta: SequenceParams | None


def make_score(ll, lengths) -> Score:
    """The :class:`Score` of per-sequence log-likelihoods ``ll (N,)`` over ``lengths (N,)`` frames."""
    ll = np.asarray(ll, np.float64)
    lengths = np.asarray(lengths)
    per = ll / lengths
    return Score(float(per.mean()), per, ll, lengths)


class MotionModel:
    """The common model protocol (subclasses set ``kind`` through :func:`~posehmm.registry.register_kind`).

    Attributes:
        kind: the registry name stored in model files.
        hierarchical: per-sequence parameters drawn from a learned prior (``score`` can adapt them).
        has_likelihood: ``score`` gives a held-out log-likelihood.
        accepts_groups: ``fit`` takes ``groups=``, the take (file) of each training sequence.
        info: the fit record (``info.summary()`` is JSON-ready), or None before ``fit``.
        preprocessing: the preprocessing pipeline as a JSON-ready dict, stored with the model.
        data_info: what it was trained on (files, counts, skeleton), stored with the model.
    """

    kind: ClassVar[str] = ""
    hierarchical: ClassVar[bool] = False
    has_likelihood: ClassVar[bool] = True
    accepts_groups: ClassVar[bool] = False
    info: Any = None
    preprocessing: dict | None = None
    data_info: dict | None = None

    def fit(self, sequences, *, callback=None, progress: bool = False) -> "MotionModel":  # pragma: no cover
        """Learn from a list of ``(T_n, D)`` arrays; returns ``self``."""
        raise NotImplementedError

    def score(self, sequences, **options) -> Score:
        """Held-out log-likelihood (:class:`Score`); kinds without a likelihood raise."""
        from .. import registry

        scorable = [k for k in registry.kinds() if registry.model_class(k).has_likelihood]
        raise InvalidValueError(f"a {self.kind} model defines no likelihood to score; models that do: "
                                f"{', '.join(scorable)}")

    def sample(self, key, num_sequences: int, num_timesteps: int) -> Samples:  # pragma: no cover
        """Generate ``num_sequences`` sequences of ``num_timesteps`` frames (:class:`Samples`)."""
        raise NotImplementedError

    def reconstruct(self, x, observed):  # pragma: no cover
        """Impute the entries of ``x (T, D)`` where ``observed`` is False (lists of both allowed)."""
        raise NotImplementedError

    def hierarchy(self) -> dict:
        """The state of the model's hierarchy as a JSON-ready dict (``fit --json`` reports it; {} for a
        model without one)."""
        return {}

    def to_file(self) -> tuple[dict, dict]:  # pragma: no cover
        """``(arrays, metadata)`` for :func:`posehmm.models.io.write_model_file`."""
        raise NotImplementedError

    @classmethod
    def from_file(cls, path, arrays: dict, meta: dict) -> "MotionModel":  # pragma: no cover
        """Rebuild a fitted model from what :func:`posehmm.models.io.read_model_file` returned."""
        raise NotImplementedError

    def save(self, path, *, preprocessing: dict | None = None) -> None:
        """Write the model (``.npz`` arrays + JSON metadata, atomically); see :mod:`posehmm.models.io`."""
        from .io import save

        save(self, path, preprocessing=preprocessing)

    @classmethod
    def load(cls, path):
        """Read a model file; an error if it holds another kind of model."""
        from .io import load

        model = load(path)
        if not isinstance(model, cls):
            raise InvalidValueError(f"{path} holds a {type(model).__name__} ({model.kind}), not a {cls.__name__}")
        return model


@contextlib.contextmanager
def iteration_bar(desc: str, callback=None, progress: bool = False, first: int = 0):
    """A ``callback(iteration, objective)`` that also shows a progress bar on stderr when ``progress``.

    The bar counts completed iterations as the fit's ``info`` does: ``iteration - first + 1``
    (``first`` = the number of the learner's first counted iteration).
    """
    if not progress:
        yield callback
        return
    bar = progress_bar(desc=desc, unit="iter")

    def step(it, value):
        bar.n = int(it) - first + 1
        bar.set_postfix(objective=f"{float(value):.6g}")
        if callback is not None:
            callback(it, value)

    try:
        yield step
    finally:
        bar.close()


__getattr__ = moved(__name__, {"centre_on_observed": "posehmm.transform:centre_on_observed",
                               "Offset": "posehmm.transform:Offset"})
