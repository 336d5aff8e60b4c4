"""Fleet teaching: M teachers for the N robots of a batched env (interactive fleet learning).

* :mod:`~torchrl_upms.fleet.allocation`: the allocation step (``t_T``, ``t_R``), tensor ops;
* :mod:`~torchrl_upms.fleet.priority_registry`, :mod:`~torchrl_upms.fleet.priorities`: the
  priorities (random, C.U.R., Fleet-ThriftyDAgger, UPMS's ``p_T``, the conformal ``U_L``) by name;
* :mod:`~torchrl_upms.fleet.teacher`: :class:`FleetTeacher`, the M teachers behind one lazy
  teacher; :mod:`~torchrl_upms.fleet.state`: its carried state, :func:`with_fleet_state`;
* :mod:`~torchrl_upms.fleet.live`: :class:`LiveSlots`, the teachers a person holds (their
  requests of the allocation: a robot, the top of the queue, release, reset);
* :mod:`~torchrl_upms.fleet.policy`: :class:`FleetPolicy`, a mixing policy on a fleet;
* :mod:`~torchrl_upms.fleet.metrics`: ROHE, idle robot-steps, hard resets, utilisation.

Passing a :class:`FleetTeacher` as the trainer's teacher runs the protocol on the fleet (the
trainer wraps its mixing policy in a :class:`FleetPolicy` and tallies the fleet's metrics).
"""

from torchrl_upms.fleet.allocation import FleetStep, allocate, check_fleet, fleet_step
from torchrl_upms.fleet.live import LiveSlots
from torchrl_upms.fleet.metrics import FleetTally, rohe, run_totals
from torchrl_upms.fleet.policy import FleetPolicy
from torchrl_upms.fleet.priorities import make_priority, priority_names
from torchrl_upms.fleet.priority_registry import (
    PRIORITIES,
    Priority,
    PriorityContext,
    PriorityEntry,
    register_priority,
)
from torchrl_upms.fleet.state import with_fleet_state
from torchrl_upms.fleet.teacher import FleetTeacher

__all__ = [
    "PRIORITIES",
    "FleetPolicy",
    "FleetStep",
    "FleetTally",
    "FleetTeacher",
    "LiveSlots",
    "Priority",
    "PriorityContext",
    "PriorityEntry",
    "allocate",
    "check_fleet",
    "fleet_step",
    "make_priority",
    "priority_names",
    "register_priority",
    "rohe",
    "run_totals",
    "with_fleet_state",
]
