"""Evaluation metrics of the paper's experiments (method.md §5.3-5.4), as plain functions of arrays.

* :mod:`~posehmm.metrics.reconstruction`: missing-body-part PCC and MSE.
* :mod:`~posehmm.metrics.synthesis`: average largest SSIM, RBF MMD, diversity.
* :mod:`~posehmm.metrics.likelihood`: per-frame test log-likelihood.
* :mod:`~posehmm.metrics.checks`: the input checks the three share.

NumPy/SciPy only: importing this package loads neither JAX nor scikit-image.
"""

from __future__ import annotations

from .likelihood import log_likelihood_summary, per_frame_log_likelihood, per_sequence_log_likelihood
from .reconstruction import hide_mask, pcc_per_channel, reconstruction_scores
from .synthesis import (
    average_largest_ssim,
    cut_windows,
    diversity,
    largest_ssim,
    median_bandwidth,
    mmd_rbf,
    ssim_training,
    stack_frames,
    synthesis_scores,
)

__all__ = [
    "hide_mask",
    "pcc_per_channel",
    "reconstruction_scores",
    "largest_ssim",
    "average_largest_ssim",
    "ssim_training",
    "median_bandwidth",
    "mmd_rbf",
    "stack_frames",
    "cut_windows",
    "diversity",
    "synthesis_scores",
    "per_sequence_log_likelihood",
    "per_frame_log_likelihood",
    "log_likelihood_summary",
]
