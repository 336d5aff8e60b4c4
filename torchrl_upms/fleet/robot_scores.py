"""The fleet's scoring step: every robot's priority from its signals, before the allocation.

:func:`score_robots` builds the priority's
:class:`~torchrl_upms.fleet.priority_registry.PriorityContext` from the step's tensordict (the
teachers' own ``U_T``, the learner's ``U_L``, the robots waiting for a reset), runs the fleet's
priority, checks its output, and, in the protocol's teacher-only episode, ranks the robots the
priority leaves at ``-inf`` last in random order (every robot wants a teacher then).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.fleet.priority_registry import PriorityContext
from torchrl_upms.fleet.state import check_priority_output


def score_robots(
    fleet, tensordict: TensorDictBase, own: torch.Tensor, reset_left: torch.Tensor
) -> torch.Tensor:
    """The priorities ``[N]`` of ``fleet``'s robots (module docstring).

    Args:
        fleet: the :class:`~torchrl_upms.fleet.teacher.FleetTeacher`.
        tensordict: the step's rows (the learner's keys written).
        own: ``[kinds, N]`` each kind of teacher's own ``U_T``.
        reset_left: ``[N]`` the reset steps each robot still owes.
    """
    n = fleet.num_robots
    context = PriorityContext(
        u_teacher=own.min(0).values,
        u_learner=tensordict.get(keys.LEARNER_UNCERTAINTY).reshape(n).float(),
        blocked=reset_left > 0,
        num_teachers=fleet.num_teachers,
        policy=fleet.policy,
        generator=fleet.generator,
        max_variance=fleet.max_variance,
        min_time=fleet.min_time,
        teacher_only=bool(getattr(fleet.policy, "teacher_only", False)),
    )
    priority = check_priority_output(fleet.priority_name, fleet.priority(tensordict, context), n)
    if context.teacher_only:  # the protocol's demonstration episode
        none = priority == float("-inf")
        priority = torch.where(none, -1e30 * (1.0 + context.tie_break(n)), priority)
    return priority
