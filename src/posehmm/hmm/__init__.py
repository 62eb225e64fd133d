"""Gaussian-HMM inference engine: single-sequence kernels that ``jax.vmap`` over padded batches.

Two layers:

* **Kernels** (unjitted, unchecked; compose them inside your own ``jit``/``vmap``/``grad``):
  :mod:`posehmm.hmm.kernels` over ``(A, pi, log_lik, mask)`` arrays (``forward_kernel``,
  ``smoother_kernel``, ``viterbi_kernel``, ``batch_smoother_summed``), and the same on an
  :class:`HMMParams` and observations: ``emissions.emission_kernel``,
  ``inference.forward_filter_kernel``, ``log_likelihood_kernel``, ``posteriors_kernel``,
  ``batch_smooth_summed_kernel``, ``sample.sample_kernel``. The learners use these.
* **Checked entry points** (exported here): validate concrete inputs with readable errors
  (skipped under tracing), then call the jitted kernels.

:mod:`posehmm.hmm.batch` is the one ragged-batch boundary; :mod:`posehmm.hmm.gradients` holds the
log-likelihood gradients.
"""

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
