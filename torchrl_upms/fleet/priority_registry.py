"""A fleet's priority functions as data, and the registry that names them.

A :class:`Priority` scores every robot of the fleet on every step (higher: a teacher is sent
there first; ``-inf``: the robot wants no teacher) from the step's tensordict and a
:class:`PriorityContext` (the teacher's and the learner's uncertainties, the robots waiting for
a reset, the mixing policy). It is a module, so a priority with a state (running statistics)
is checkpointed with the teacher that holds it. :func:`bind` is called once, before any step,
with the mixing policy: a priority that needs what the policy lacks (a safety critic, UPMS's
weights, the conformal calibration) says so there. The built-in entries are in
:mod:`~torchrl_upms.fleet.priorities`; adding one is one :func:`register_priority` call.

Examples:
    >>> entry = PriorityEntry("zero", lambda: ConstantPriority(0.0), "every robot equal", "-")
    >>> entry.name, type(entry.make()).__name__
    ('zero', 'ConstantPriority')
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_upms import keys


@dataclass
class PriorityContext:
    """What a priority reads besides the tensordict, every tensor ``[N]``.

    Attributes:
        u_teacher: the teacher's own ``U_T`` on every robot (before the fleet masks the
            robots it does not attend).
        u_learner: the learner's ``U_L``.
        blocked: the robots waiting for their hard reset.
        num_teachers: ``M``.
        policy: the mixing policy (None when the teacher is used alone).
        generator: the fleet's seeded generator (tie-breaks, random allocation).
        max_variance: the largest action variance (``((high - low) / 2)^2`` averaged over the
            action's dimensions; 1 without bounds), to express ``U_L`` as a fraction of it.
        min_time: ``t_T`` (a teacher stays at least this many steps).
        teacher_only: the protocol's teacher-only episode (every robot wants a teacher then).
    """

    u_teacher: torch.Tensor
    u_learner: torch.Tensor
    blocked: torch.Tensor
    num_teachers: int
    policy: Any
    generator: torch.Generator
    max_variance: float = 1.0
    min_time: int = 0
    teacher_only: bool = False

    def risk(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The policy's safety critic's risk ``1 - Q(s, a_L)`` of the learner's action, ``[N]``."""
        critic = getattr(self.policy, "critic", None)
        assert critic is not None, "bind() checks the policy has a safety critic"
        action = tensordict.get(keys.LEARNER_ACTION)
        return critic.risk(tensordict, action).reshape(-1)

    def tie_break(self, n: int) -> torch.Tensor:
        """Uniform ``[n]`` draws in ``[0, 1)`` from the fleet's generator."""
        return torch.rand(n, generator=self.generator).to(self.u_learner.device)


class Priority(nn.Module):
    """A fleet priority: :meth:`forward` returns float ``[N]`` (``-inf``: wants no teacher)."""

    def bind(self, policy: Any) -> None:
        """Checks, before any step, that ``policy`` gives what this priority reads."""

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        """The priority of every robot, float ``[N]`` (``-inf``: it wants no teacher). Subclasses
        implement it from ``tensordict`` (one step of the fleet) and ``context``."""
        raise NotImplementedError


class ConstantPriority(Priority):
    """Every robot scored ``value`` (a test's or a user's fixed priority)."""

    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = float(value)

    def forward(self, tensordict: TensorDictBase, context: PriorityContext) -> torch.Tensor:
        return torch.full_like(context.u_learner, self.value)


@dataclass(frozen=True)
class PriorityEntry:
    """A named priority.

    Attributes:
        name: the registry name.
        factory: ``factory(**params)`` builds the :class:`Priority`.
        description: one line for tables and ``--help``.
        source: where it comes from (paper, file and lines).
    """

    name: str
    factory: Callable[..., Priority]
    description: str
    source: str

    def make(self, **params) -> Priority:
        """Builds the priority: ``factory(**params)``."""
        return self.factory(**params)


PRIORITIES: dict[str, PriorityEntry] = {}


def register_priority(entry: PriorityEntry) -> PriorityEntry:
    """Adds ``entry`` to the registry (its name must be new)."""
    if entry.name in PRIORITIES:
        raise ValueError(f"Priority {entry.name!r} is already registered.")
    PRIORITIES[entry.name] = entry
    return entry


def check_policy_has(policy: Any, attribute: str, priority: str, what: str) -> None:
    """Raises a ``ValueError`` naming ``priority`` when ``policy`` has no ``attribute``."""
    if getattr(policy, attribute, None) is None:
        raise ValueError(
            f"The fleet priority {priority!r} reads {what}, which the mixing policy "
            f"({type(policy).__name__}) does not have."
        )
