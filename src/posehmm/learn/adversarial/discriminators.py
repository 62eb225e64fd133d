"""The one table from a configuration's ``discriminator`` name to its
:class:`~posehmm.learn.discriminator.Discriminator`.

To add a discriminator: write its module with one ``Discriminator`` instance, add it here, and add
its name to :data:`posehmm.configs.adversarial.DISCRIMINATORS` (the JAX-free list the configuration
is validated against; ``tests/test_adversarial.py`` checks that the two agree).
"""

from __future__ import annotations

from ...configs.adversarial import DISCRIMINATORS
from ...errors import InvalidValueError
from ..cnn_discriminator import TEMPORAL_CNN
from ..discriminator import HMM_PAIR, Discriminator

__all__ = ["DISCRIMINATORS_BY_NAME", "get_discriminator"]

DISCRIMINATORS_BY_NAME: dict[str, Discriminator] = {"hmm": HMM_PAIR, "cnn": TEMPORAL_CNN}


def get_discriminator(kind: str | Discriminator) -> Discriminator:
    """The :class:`~posehmm.learn.discriminator.Discriminator` named ``kind`` (one of
    :data:`~posehmm.configs.adversarial.DISCRIMINATORS`); a ``Discriminator`` is returned as it is."""
    if isinstance(kind, Discriminator):
        return kind
    try:
        return DISCRIMINATORS_BY_NAME[kind]
    except (KeyError, TypeError):
        raise InvalidValueError(f"discriminator must be one of {', '.join(map(repr, DISCRIMINATORS))}, "
                                f"got {kind!r}") from None
