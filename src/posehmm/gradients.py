"""Alias of :mod:`posehmm.hmm.gradients` (the gradients are part of the engine); kept for existing imports."""

from .hmm.gradients import METHODS, batch_loglik_grad, logit_grads, loglik_grad, softmax_logit_grad

__all__ = ["METHODS", "loglik_grad", "batch_loglik_grad", "softmax_logit_grad", "logit_grads"]
