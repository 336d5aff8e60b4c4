"""The conformal rule's label probabilities, and its audit: a label asked on a random share of
the learner's own steps.

The rule's own labels arrive only where the teacher acts: where the learner drives an absent
teacher's state, the label probability is 0 and the IQT guarantee
(:mod:`~torchrl_upms.mixing.quantile_tracking`) never reaches it, so the coverage on the labels
is the coverage of the teacher's corrections, not of the learner's interval on its own states.
With ``audit = a > 0`` every row the learner (or the explorer) drives is also labelled with
probability ``a``: the teacher is asked for its action there (a query, counted as one; the
learner's action still runs), so every step's label probability is at least ``a``::

    pi = p + (1 - p) * a

(``p`` the probability the rule gives the teacher the row), the weight of every label is
``1 / pi`` (``1 / a`` on a learner-driven row of an absent teacher), and the audit labels,
uniform over the learner-driven rows, give the interval's coverage there
(``conformal_audit_coverage_*``), beside the coverage of every label (``conformal_coverage_*``).
A person (an :class:`~torchrl_upms.contracts.IntermittentTeacher`) is audited only on the rows
where they give a command; a fleet only on the robots a teacher attends.

Examples:
    >>> import torch
    >>> label_probability(torch.tensor([0.0, 0.5, 1.0]), audit=0.1).tolist()
    [0.10000000149011612, 0.550000011920929, 1.0]
    >>> check_audit(0.05, "acting", max_weight=10.0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: audit=0.05 gives a learner-driven label the weight 1 / audit = 20, above ...
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.checks import check_real
from torchrl_upms.contracts import LazyTeacher
from torchrl_upms.mixing._shared import is_deterministic
from torchrl_upms.mixing.decision import Decision
from torchrl_upms.mixing.query import TeacherQuery


def acting_probability(
    policy, tensordict: TensorDictBase, decision: Decision, u_t: torch.Tensor, u_l: torch.Tensor
) -> torch.Tensor:
    """The probability ``policy``'s rule gives the teacher each row (the rule's label ``p``):
    UA-RPM's ``p_T``, with UA-RS's hand-over to ``E'`` when an explorer is given, 1 where a
    sticky teacher holds control; under a deterministic exploration type, 1 where it acts."""
    if is_deterministic():
        return (decision.source == keys.SOURCE_TEACHER).float()
    p_t = decision.p_teacher
    if policy.explorer is None:
        return p_t
    alpha_t, alpha_l = decision.alpha_teacher, decision.alpha_learner
    if policy.explore_weight == "chosen":
        keep_t, keep_l = p_t, 1.0 - p_t
    else:
        keep_t, keep_l = alpha_t, alpha_l
    p = p_t * (keep_t + (1.0 - keep_t) * alpha_t) + (1.0 - p_t) * (1.0 - keep_l) * alpha_t
    if policy.handback == "sticky":
        p = torch.where(policy.held(tensordict, u_t, u_l), 1.0, p)
    return p


def check_audit(audit: float, query: str, max_weight: float) -> float:
    """``audit`` in ``[0, 1)``, with ``query="acting"`` and a weight clip that keeps ``1 /
    audit`` (each error names ``audit``)."""
    check_real("audit", audit, 0.0, 1.0, high_open=True)
    if audit > 0 and query != "acting":
        raise ValueError(
            f"audit={audit} labels a share of the learner's steps; with query={query!r} every "
            "row is labelled already: give query='acting' (or audit=0)."
        )
    if audit > 0 and 1.0 / audit > max_weight + 1e-9:
        raise ValueError(
            f"audit={audit} gives a learner-driven label the weight 1 / audit = {1 / audit:.4g}, "
            f"above max_weight={max_weight}: pass max_weight >= {1 / audit:.4g} (or a larger "
            "audit)."
        )
    return float(audit)


def label_probability(p_label: torch.Tensor, audit: float) -> torch.Tensor:
    """``p + (1 - p) * audit``: the probability a row is labelled by the rule or the audit."""
    return p_label + (1.0 - p_label) * audit


def draw_audit(
    out: TensorDictBase, labelled: torch.Tensor, given: torch.Tensor, audit: float
) -> torch.Tensor:
    """Bool ``[*B, 1]``: the unlabelled rows the teacher did not drive (and could label,
    ``given``) drawn with probability ``audit``."""
    source = out.get(keys.MIX_SOURCE).reshape(labelled.shape)
    candidates = ~labelled & given & (source != keys.SOURCE_TEACHER)
    return candidates & (torch.rand(labelled.shape, device=labelled.device) < audit)


def ask_audit(policy, out: TensorDictBase, audited: torch.Tensor) -> None:
    """Asks ``policy``'s teacher for its action on the ``audited`` rows and records them as
    queried (``("teacher", "action")``, ``("teacher", "queried")``); the executed action is
    left as it is."""
    batch = out.batch_size
    mask = audited.reshape(batch)
    if not bool(mask.any()):
        return
    teacher_action = out.get(keys.TEACHER_ACTION).clone()
    if isinstance(policy.teacher, LazyTeacher):
        like = out.get(keys.LEARNER_ACTION)
        values = TeacherQuery(policy.teacher, out, like=like, spec=policy.action_spec)(mask)[mask]
    else:  # a module: the step wrote only the asked rows' actions, so it runs on these again
        values = policy.teacher(out[mask].clone()).get(keys.TEACHER_ACTION)
    teacher_action[mask] = values.to(teacher_action.dtype).reshape(teacher_action[mask].shape)
    out.set(keys.TEACHER_ACTION, teacher_action)
    out.set(keys.TEACHER_QUERIED, out.get(keys.TEACHER_QUERIED) | audited.reshape(*batch, 1))
