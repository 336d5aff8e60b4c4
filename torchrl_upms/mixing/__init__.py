"""Mixing rules: who acts at each step, teacher, learner or explorer.

* :mod:`~torchrl_upms.mixing.base`: :class:`MixPolicyBase` (the shared mechanics),
  :class:`Decision`, :func:`confidence`;
* :mod:`~torchrl_upms.mixing.upms`: :func:`rational_weights` and :class:`RationalMixPolicy`
  (UPMS);
* :mod:`~torchrl_upms.mixing.baselines`: DAgger and kin on the same machinery.
"""

from torchrl_upms.mixing.base import Decision, MixPolicyBase, check_uncertainty, confidence
from torchrl_upms.mixing.baselines import (
    AggreVaTePolicy,
    BetaMixPolicy,
    DropoutDAggerPolicy,
    EnsembleDAggerPolicy,
    TakeoverPolicy,
    TeacherPolicy,
)
from torchrl_upms.mixing.query import TeacherQuery
from torchrl_upms.mixing.upms import RationalMixPolicy, rational_weights

__all__ = [
    "AggreVaTePolicy",
    "BetaMixPolicy",
    "Decision",
    "DropoutDAggerPolicy",
    "EnsembleDAggerPolicy",
    "MixPolicyBase",
    "RationalMixPolicy",
    "TakeoverPolicy",
    "TeacherPolicy",
    "TeacherQuery",
    "check_uncertainty",
    "confidence",
    "rational_weights",
]
