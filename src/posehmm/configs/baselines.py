"""Configurations of the paper's baselines (CRBM, ERD, GPDM, TSBN), with the bounds of every field
(:mod:`posehmm.configs.fields`). Each baseline's constructor takes exactly these fields. No JAX."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .fields import check, option
from .hmm import MAX_SEED

__all__ = ["CRBMConfig", "ERDConfig", "GPDMConfig", "TSBNConfig", "MAX_BOUND_SAMPLES"]

_UNITS = 100_000       # hidden units, layer widths, windows: generous, but bounded
_STEPS = 10_000_000    # epochs / optimiser steps
MAX_BOUND_SAMPLES = 4096
"""Most paths of TSBN's importance-weighted bound (``num_bound_samples``). ``score`` draws them 64
at a time (peak about 220 MB on the demo data, 8 x 120 frames, H = 100, float64, whatever the count),
so the cap bounds run time, which is linear in the paths: 15 to 35 s for 4096 on the demo data on
two CPU cores, 3 to 8 ms a path (the old in-bounds 100 000 would take 5 to 13 min there, and drawn in
one block it asked for 9 GB and more); the bound gains little past a few hundred paths."""


class _Config:
    def __post_init__(self):
        check(self, prefix=f"{self.label} ")

    def to_dict(self) -> dict:
        """JSON-ready constructor arguments (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class CRBMConfig(_Config):
    """The conditional RBM (Taylor, Hinton & Roweis 2006): ``num_hidden`` binary units, ``order``
    past frames, CD-``cd_steps`` learning with momentum and weight decay, mean-field / Gibbs
    iterations for imputation and sampling, seed windows for sampling."""

    label = "CRBM"
    num_hidden: int = option(100, low=1, high=_UNITS)
    order: int = option(3, low=1, high=1000)
    learning_rate: float = option(1e-3, low=0.0)
    momentum: float = option(0.9, low=0.0)
    weight_decay: float = option(2e-4, low=0.0)
    num_epochs: int = option(200, low=1, high=_STEPS)
    batch_size: int = option(100, low=1, high=_UNITS)
    cd_steps: int = option(1, low=1, high=1000)
    num_meanfield: int = option(20, low=1, high=10_000)
    num_gibbs: int = option(30, low=1, high=10_000)
    init_scale: float = option(0.01, low=0.0)
    num_seed_windows: int = option(256, low=1, high=_UNITS)
    seed: int = option(0, low=0, high=MAX_SEED)


@dataclass(frozen=True)
class ERDConfig(_Config):
    """The encoder-recurrent-decoder (Fragkiadaki et al. 2015): LSTM ``num_hidden`` x ``num_layers``
    between MLP encoder / decoder layers, trained on ``window``-frame clips with input noise."""

    label = "ERD"
    num_hidden: int = option(128, low=1, high=_UNITS)
    num_layers: int = option(2, low=1, high=100)
    encoder_sizes: tuple[int, ...] = option((128,), low=1, high=_UNITS, empty=True)
    decoder_sizes: tuple[int, ...] = option((128,), low=1, high=_UNITS, empty=True)
    window: int = option(30, low=1, high=_UNITS)
    batch_size: int = option(16, low=1, high=_UNITS)
    num_steps: int = option(1000, low=1, high=_STEPS)
    learning_rate: float = option(1e-3, low=0.0)
    clip_norm: float = option(5.0, low=0.0)
    noise_std: float = option(0.1, low=0.0)
    seed_length: int = option(10, low=1, high=_UNITS)
    num_seed_windows: int = option(1024, low=1, high=_UNITS)
    seed: int = option(0, low=0, high=MAX_SEED)


@dataclass(frozen=True)
class GPDMConfig(_Config):
    """The Gaussian process dynamical model (Wang, Fleet & Hertzmann 2008): ``latent_dim`` latent
    dimensions, MAP by L-BFGS (``num_iters``; ``recon_iters`` for imputation) on at most
    ``max_frames`` frames; ``dynamics_weight`` and ``jitter`` None for the defaults."""

    label = "GPDM"
    latent_dim: int = option(3, low=1, high=1000)
    num_iters: int = option(300, low=1, high=_STEPS)
    recon_iters: int = option(200, low=1, high=_STEPS)
    max_frames: int = option(600, low=1, high=_UNITS)
    dynamics_weight: float | None = option(None, kind="float", low=0.0)
    jitter: float | None = option(None, kind="float", low=0.0)
    seed: int = option(0, low=0, high=MAX_SEED)


@dataclass(frozen=True)
class TSBNConfig(_Config):
    """The temporal sigmoid belief network (Gan et al. 2015): ``num_hidden`` binary units, trained
    on the variational bound with ``num_samples`` paths per sequence (the score-function baseline
    needs at least 2); ``num_bound_samples`` paths for the importance-weighted bound of ``score``."""

    label = "TSBN"
    num_hidden: int = option(100, low=1, high=_UNITS)
    num_epochs: int = option(300, low=1, high=_STEPS)
    batch_size: int = option(16, low=1, high=_UNITS)
    num_samples: int = option(4, low=2, why="the baseline of each path's learning signal needs other paths")
    learning_rate: float = option(3e-3, low=0.0, low_open=True)
    clip: float = option(10.0, low=0.0, low_open=True)
    init_scale: float = option(0.01, low=0.0, low_open=True)
    num_meanfield: int = option(20, low=1, high=10_000)
    num_bound_samples: int = option(64, low=1, high=MAX_BOUND_SAMPLES,
                                    why="score draws the bound's paths 64 at a time: its memory stays flat but its "
                                        "run time grows with them")
    seed: int = option(0, low=0, high=MAX_SEED)
