"""Gaussian-HMM inference engine: single-sequence kernels that ``jax.vmap`` over padded batches.

Two tiers:

* **Array kernels**, :mod:`posehmm.hmm.kernels`: unjitted, unchecked functions of
  ``(A, pi, log_lik, mask)`` arrays (``forward_kernel``, ``smoother_kernel``, ``viterbi_kernel``,
  ``batch_smoother_summed``); compose them inside your own ``jit``/``vmap``/``grad``.
* **Checked entry points**: ``inference.forward_filter``, ``log_likelihood``, ``posteriors``,
  ``viterbi.viterbi``, ``sample.sample`` and ``emissions.emission_log_likelihoods`` (all exported
  here), and ``gradients.loglik_grad`` / ``batch_loglik_grad``. They validate concrete inputs with
  readable errors and run programs jitted once per shape; on traced values the checks are skipped,
  so jitted callers (the learners, the models) call them directly.

:mod:`posehmm.hmm.batch` is the one ragged-batch boundary (``pad_batch`` is exported here);
:mod:`posehmm.hmm.gradients` (its one public path) holds the log-likelihood gradients.
``HMMParams`` lives in :mod:`posehmm.params` and is exported here too, so ``from posehmm import hmm``
is all a user of the engine needs.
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
