"""The built-in fleet priorities, one
:func:`~torchrl_upms.fleet.priority_registry.register_priority` call each, and
:func:`make_priority`.

* ``"random"``: a fresh uniform draw per robot and step, or the reference's budgeted random
  (:class:`~torchrl_upms.fleet.fleet_dagger.RandomPriority`);
* ``"cur"``: Fleet-DAgger's C.U.R. (constraint violation, then uncertainty, then risk;
  :class:`~torchrl_upms.fleet.fleet_dagger.CURPriority`);
* ``"thrifty"``: Fleet-ThriftyDAgger (z-scored risk and novelty, weighted);
* ``"upms"``: the UPMS rule's ``p_T`` (``("mix", "p_teacher")``) with the teacher's own ``U_T``;
* ``"conformal"``: the conformal rule's calibrated ``U_L`` (``("conformal", "uncertainty")``).

The Fleet-DAgger ones follow its benchmark (BerkeleyAutomation/ifl_benchmark at d35f0f8,
``iflb/allocations/``), read for facts; each class says where it differs.

Examples:
    >>> sorted(PRIORITIES)
    ['conformal', 'cur', 'random', 'thrifty', 'upms']
    >>> make_priority("cur", order="CU").order
    'CU'
    >>> make_priority("fifo")
    Traceback (most recent call last):
    ...
    ValueError: Unknown fleet priority 'fifo'; known: conformal, cur, random, thrifty, upms.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms.checks import check_probability, check_real
from torchrl_upms.fleet.fleet_dagger import NONE, CURPriority, RandomPriority, lexicographic
from torchrl_upms.fleet.priority_registry import (
    PRIORITIES,
    Priority,
    PriorityContext,
    PriorityEntry,
    check_policy_has,
    register_priority,
)
from torchrl_upms.mixing.upms import rational_weights

__all__ = ["CURPriority", "RandomPriority", "lexicographic", "make_priority", "priority_names"]


class ThriftyPriority(Priority):
    """Fleet-ThriftyDAgger: ``alpha * z(risk) + (1 - alpha) * z(novelty)``, then C, ties random.

    As ``TD_allocation.py`` (lines 14-51) and ``cfg/TD_allocation.yaml``: z-scores over every
    value seen so far, this step's included (lines 21-24, ``eps`` in the denominator); a
    combination at or below ``threshold`` counts 0 (lines 36-38), and a robot at 0 that is not
    waiting for a reset wants no teacher (lines 39-43); robots are sorted by the combination,
    then C, then a random draw (line 44). Novelty is the learner's ``U_L``. Differs: the risk is
    the rule's safety critic's (ThriftyDAgger's ``1 - Q``, staying safe; the reference's
    scripts use a goal critic, ``scripts/thriftydagger.sh``); without a critic give
    ``alpha_weight=0`` (novelty alone). The defaults are the yaml's (``cfg/TD_allocation.yaml``
    lines 2, 6); the paper's run (``scripts/thriftydagger.sh`` line 3, AllegroHand only) passes
    ``alpha_weight`` 0.25 and a threshold of 3.25 with a goal critic and no safety critic. The
    running sums are buffers (checkpointed).

    Args:
        alpha_weight: the risk's weight, in ``[0, 1]``.
        threshold: the combination's threshold (0.15 there).
        eps: added to the standard deviations.
    """

    sums: torch.Tensor

    def __init__(self, alpha_weight: float = 0.5, threshold: float = 0.15, eps: float = 1e-4):
        super().__init__()
        check_probability("alpha_weight", alpha_weight)
        check_real("threshold", threshold)
        check_real("eps", eps, low=0, low_open=True)
        self.alpha, self.threshold, self.eps = float(alpha_weight), float(threshold), float(eps)
        self.register_buffer("sums", torch.zeros(5, dtype=torch.float64))  # n, r, r^2, u, u^2

    def bind(self, policy) -> None:
        if self.alpha > 0:
            what = "a safety critic (without one use alpha_weight=0: novelty alone)"
            check_policy_has(policy, "critic", "thrifty", what)

    def _zscores(self, values: torch.Tensor, first: int) -> torch.Tensor:
        n = self.sums[0]
        mean = self.sums[first] / n
        std = (self.sums[first + 1] / n - mean**2).clamp_min(0).sqrt()
        return ((values.double() - mean) / (std + self.eps)).float()

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        novelty = context.u_learner
        risk = context.risk(tensordict) if self.alpha > 0 else torch.zeros_like(novelty)
        r, u = risk.double().cpu(), novelty.double().cpu()
        n = torch.tensor(float(len(r)), dtype=torch.float64)
        step = torch.stack([n, r.sum(), (r**2).sum(), u.sum(), (u**2).sum()])
        self.sums += step.to(self.sums.device)
        combined = self.alpha * self._zscores(risk, 1) + (1 - self.alpha) * self._zscores(u, 3)
        combined = torch.where(combined <= self.threshold, 0.0, combined.to(novelty))
        cv = context.blocked.float()
        rank = lexicographic([combined, cv], context.tie_break(len(cv)))
        return torch.where((combined > 0) | context.blocked, rank, NONE)


class UPMSPriority(Priority):
    """The UPMS rule's ``p_T = alpha_T / (alpha_T + alpha_L)`` (``("mix", "p_teacher")``), from
    the teacher's own ``U_T`` and the learner's ``U_L`` as the rule weighs them (its ``k``,
    ``eps``, hooks and ``on_impossible``): the probability the rule would give the teacher
    were it there. The teacher's ``U_T`` of a robot it does not attend is the one it reports
    (a remote operator's overview of the fleet). Robots waiting for a reset come first (C, as
    in C.U.R.: a stopped robot's signals say nothing of it); ``p_T <= threshold`` wants none.
    The library's own signal (UPMS, :mod:`~torchrl_upms.mixing.upms`).
    """

    def __init__(self, threshold: float = 0.0) -> None:
        super().__init__()
        self.threshold = float(check_probability("threshold", threshold))

    def bind(self, policy) -> None:
        for name in ("k", "eps", "on_impossible"):
            check_policy_has(policy, name, "upms", f"UPMS's weights ({name})")

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        policy, shape = context.policy, (*tensordict.batch_size, 1)
        u_t = policy.weighed_uncertainty(tensordict, context.u_teacher.reshape(shape))
        u_l = policy.weighed_learner_uncertainty(tensordict, context.u_learner.reshape(shape))
        _, _, p, impossible = rational_weights(u_t, u_l, policy.k, policy.eps, validate=False)
        if policy.on_impossible != "learner":
            p = torch.where(impossible, 1.0, p)
        p = p.reshape(-1)
        score = torch.where(p > self.threshold, p, NONE)
        return torch.where(context.blocked, float("inf"), score)


class ConformalPriority(Priority):
    """The conformal rule's calibrated ``U_L`` (``("conformal", "uncertainty")``,
    :mod:`~torchrl_upms.mixing.conformal`): ``q_t * max_j sigma_j / tau``, 1 where the
    calibrated interval reaches the teacher's tolerance, which is where the rule itself calls
    an absent teacher in: robots at or below ``threshold`` (1 by default) want none. Robots
    waiting for a reset come first (C, as in C.U.R.). The library's own signal.
    """

    def __init__(self, threshold: float = 1.0) -> None:
        super().__init__()
        self.threshold = float(check_real("threshold", threshold, low=0))

    def bind(self, policy) -> None:
        check_policy_has(policy, "calibrated_uncertainty", "conformal", "a calibrated U_L")

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        u = context.policy.calibrated_uncertainty(tensordict).reshape(-1)
        score = torch.where(u > self.threshold, u, NONE)
        return torch.where(context.blocked, float("inf"), score)


def priority_names() -> list[str]:
    """The registered names, sorted."""
    return sorted(PRIORITIES)


def make_priority(name: str, **params) -> Priority:
    """The registered priority ``name`` built with ``params``.

    Raises:
        ValueError: an unknown name (the known ones are listed).
    """
    if name not in PRIORITIES:
        raise ValueError(f"Unknown fleet priority {name!r}; known: {', '.join(priority_names())}.")
    return PRIORITIES[name].make(**params)


def priority_named(priority: str | Priority, params: dict | None = None) -> tuple[str, Priority]:
    """``(name, priority)``: a registered name built with ``params`` (:func:`make_priority`),
    or a :class:`Priority` given as it is (named by its class)."""
    if isinstance(priority, str):
        return priority, make_priority(priority, **(params or {}))
    return type(priority).__name__, priority


IFLB = "Hoque et al., Fleet-DAgger (CoRL 2022); BerkeleyAutomation/ifl_benchmark iflb/allocations"
register_priority(
    PriorityEntry("random", RandomPriority, "uniform random robots", f"{IFLB}/random_allocation.py")
)
register_priority(
    PriorityEntry(
        "cur", CURPriority, "constraint, uncertainty, risk, in order", f"{IFLB}/CUR_allocation.py"
    )
)
register_priority(
    PriorityEntry(
        "thrifty",
        ThriftyPriority,
        "z-scored risk and novelty, weighted (Fleet-ThriftyDAgger)",
        f"{IFLB}/TD_allocation.py",
    )
)
register_priority(
    PriorityEntry(
        "upms", UPMSPriority, "the UPMS rule's p_T with the teacher's own U_T", "this library"
    )
)
register_priority(
    PriorityEntry(
        "conformal", ConformalPriority, "the conformal rule's calibrated U_L", "this library"
    )
)
