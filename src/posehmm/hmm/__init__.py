"""Gaussian-HMM inference engine: single-sequence kernels that ``jax.vmap`` over padded batches."""

from .batch import pad_batch as pad_batch
from .emissions import emission_log_likelihoods as emission_log_likelihoods
from .inference import Filtered as Filtered
from .inference import Posterior as Posterior
from .inference import forward_filter as forward_filter
from .inference import log_likelihood as log_likelihood
from .inference import posteriors as posteriors
from ..params import HMMParams as HMMParams
from .params import random_params as random_params
from .sample import sample as sample
from .viterbi import viterbi as viterbi

__all__ = [
    "HMMParams",
    "Filtered",
    "Posterior",
    "emission_log_likelihoods",
    "forward_filter",
    "log_likelihood",
    "posteriors",
    "viterbi",
    "sample",
    "pad_batch",
    "random_params",
]
