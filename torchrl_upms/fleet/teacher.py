"""FleetTeacher: M teachers for the N robots of a batched env, allocated on every step.

The fleet is a lazy teacher (:class:`~torchrl_upms.modules.teachers.TeacherBase`) in front
of the M teachers: its uncertainty step runs the teachers' own uncertainty steps on every
robot, scores the robots (a :class:`~torchrl_upms.fleet.priority_registry.Priority`), allocates the
teachers (:func:`~torchrl_upms.fleet.allocation.fleet_step`: ``t_T``, ``t_R``) and reports
``U_T = inf`` wherever no teacher attends or the robot idles for its reset, so any mixing rule
sees a teacher only where one is; its action step asks a teacher only on the rows it attends
(zeros elsewhere). In the protocol's teacher-only episode (episode 0) every robot wants a
teacher: those the priority leaves at ``-inf`` come last, in random order. The learner runs
first (``reads_learner_action``): the priorities read ``U_L`` and the learner's action.
:class:`~torchrl_upms.fleet.policy.FleetPolicy` finishes the step (the no-op of idle robots,
labels only where a teacher attends).

The M teachers are given as one module (M teachers of one kind: scripts, or
:class:`~torchrl_upms.human.simulated.SimulatedHuman` s with the same flaws) or as M modules,
repeats allowed (``[script] * 8 + [human] * 2``): each distinct module runs once per step on
the whole batch (a loop over the kinds, never over teachers or robots), and each robot takes
the outputs of its teacher's kind. A :class:`SimulatedHuman` 's history is carried per robot
(its delay reads what that robot showed). The hook for one live person:
:meth:`FleetTeacher.register_allocation_hook` tells, every step, which robot each teacher
attends (the robot a person's screen and device should switch to). A person who chooses their
robot holds a live slot (``live_slots``): the allocation leaves it to their requests
(:meth:`FleetTeacher.request`, :meth:`FleetTeacher.release`, :meth:`FleetTeacher.reset`;
:mod:`~torchrl_upms.fleet.live`).

The per-robot state (who attends, for how long, the reset still owed) is carried from step to
step in the tensordict (:meth:`FleetTeacher.make_tensordict_primer`), like
``("teacher", "in_control")``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import TensorSpec
from torchrl.envs import TensorDictPrimer

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_callable, check_instance, check_int
from torchrl_upms.fleet.allocation import FleetStep, blocked_after, check_fleet, fleet_step
from torchrl_upms.fleet.live import LiveSlots, given_labels
from torchrl_upms.fleet.priorities import priority_named
from torchrl_upms.fleet.priority_registry import Priority
from torchrl_upms.fleet.robot_scores import score_robots
from torchrl_upms.fleet.state import (
    distinct,
    fleet_keys,
    fleet_primer,
    initial_state,
    max_variance,
    teacher_slots,
)
from torchrl_upms.modules.teachers import TeacherBase


class FleetTeacher(TeacherBase):
    """M teachers allocated to the N robots of a batched env (module docstring).

    Args:
        teachers: one lazy teacher (M of its kind: ``num_teachers``) or M (repeats run once).
        num_robots: N, the env's batch.
        num_teachers: M (with one module; checked against the sequence otherwise).
        priority: a registered name (:mod:`~torchrl_upms.fleet.priorities`) or a
            :class:`~torchrl_upms.fleet.priority_registry.Priority`; ``priority_params`` go to a
            name.
        min_time: ``t_T``, the steps a teacher stays at least.
        reset_time: ``t_R``, the attended steps a hard reset takes.
        violation_key: the env's bool ``[*B, 1]`` constraint flag, read when a step begins (the
            previous step's outcome); None: no hard resets.
        action_spec: the action's spec (its bounds scale ``U_L`` for C.U.R.).
        seed: the fleet's generator (tie-breaks, random priorities).
        live_slots: the teacher ids a person holds, left to their requests (:meth:`request`,
            :meth:`release`, :meth:`reset`; :mod:`~torchrl_upms.fleet.live`).
        teleoperate: an attended robot is teleoperated (its teacher acts whatever the rule
            chose, as in Fleet-DAgger; :class:`~torchrl_upms.fleet.policy.FleetPolicy`);
            False: the mixing rule decides who acts on it.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.modules.teachers import GatedTeacher
        >>> script = GatedTeacher(lambda td: -td["observation"], lambda td: td["observation"] > 0,
        ...                       sticky=False)
        >>> fleet = FleetTeacher(script, num_robots=3, num_teachers=1, priority="random")
        >>> td = TensorDict({"observation": torch.ones(3, 1),
        ...                  ("learner", "uncertainty"): torch.zeros(3, 1),
        ...                  ("learner", "action"): torch.zeros(3, 1),
        ...                  **fleet.initial_state(3)}, [3])
        >>> u = fleet.uncertainty_step(td)["teacher", "uncertainty"]
        >>> int(torch.isfinite(u).sum()), int((td["fleet", "teacher"] >= 0).sum())
        (1, 1)
    """

    reads_learner_action = True

    def __init__(
        self,
        teachers: TeacherBase | Sequence[TeacherBase],
        *,
        num_robots: int,
        num_teachers: int | None = None,
        priority: str | Priority = "cur",
        priority_params: dict | None = None,
        min_time: int = 5,
        reset_time: int = 5,
        violation_key: NestedKey | None = keys.OUT_OF_BOUNDS,
        action_spec: TensorSpec | None = None,
        seed: int = 0,
        live_slots: Sequence[int] = (),
        teleoperate: bool = False,
    ) -> None:
        slots = teacher_slots(teachers, num_teachers)
        check_fleet(num_robots, len(slots), min_time, reset_time)
        check_instance("priority", priority, (str, Priority))
        check_instance("action_spec", action_spec, TensorSpec, optional=True)
        check_int("seed", seed)
        check_bool("teleoperate", teleoperate)
        live = LiveSlots(live_slots, len(slots), num_robots)
        super().__init__()
        self.live, self.teleoperate = live, teleoperate
        kinds, kind_of = distinct(slots)
        self.kinds: Sequence[TeacherBase] = torch.nn.ModuleList(kinds)  # type: ignore[assignment]
        self.register_buffer("kind_of", kind_of)
        self.num_robots, self.num_teachers = int(num_robots), len(slots)
        self.min_time, self.reset_time = int(min_time), int(reset_time)
        self.priority_name, self.priority = priority_named(priority, priority_params)
        self.violation_key = violation_key
        self.max_variance = max_variance(action_spec)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.policy = None
        self._hooks: list[Callable[[FleetStep], None]] = []
        self._action_dim: int | None = None
        self.in_keys, self.action_in_keys = fleet_keys(kinds, violation_key)

    # ------------------------------------------------------------------ set-up
    def bind(self, policy) -> None:
        """Gives the priority the mixing policy it reads (checked now, before any step)."""
        self.priority.bind(policy)
        self.__dict__["policy"] = policy  # not a submodule: the policy holds this teacher

    def register_allocation_hook(self, hook: Callable[[FleetStep], None]) -> None:
        """Calls ``hook(step)`` after every allocation (a live person's screen follows it)."""
        self._hooks.append(check_callable("hook", hook))

    def request(self, slot: int, robot: int | None = None) -> None:
        """Sends live ``slot`` to ``robot`` (None: the top of the queue) at the next step."""
        self.live.request(slot, robot)

    def release(self, slot: int) -> None:
        """Frees live ``slot``'s robot at the next step."""
        self.live.release(slot)

    def reset(self, slot: int) -> None:
        """Live ``slot``'s person performs the hard reset of their robot from the next step."""
        self.live.reset(slot)

    def gave_label(self, batch: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B]``: each attended row's teacher gave its action (``fleet.live``)."""
        return given_labels(self.kinds, self.kind_of, batch)

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """The transform carrying the fleet's state (``fleet.state.fleet_primer``)."""
        return fleet_primer()

    def initial_state(self, num_robots: int) -> dict:
        """The carried state after a reset (``fleet.state.initial_state``)."""
        return initial_state(num_robots)

    def get_extra_state(self) -> dict:
        """The generator's state (tie-breaks, random priorities), saved with ``state_dict``."""
        return {"generator": self.generator.get_state()}

    def set_extra_state(self, state: dict) -> None:
        """Restores the generator's state :meth:`get_extra_state` saved."""
        self.generator.set_state(state["generator"])

    # -------------------------------------------------------------------- step
    def _carried(self, tensordict: TensorDictBase, key: NestedKey) -> torch.Tensor:
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"FleetTeacher reads {key!r}, which is missing: append "
                "fleet.make_tensordict_primer() to the env (with_fleet_state(env, fleet))."
            )
        return value.reshape(-1)

    def uncertainty_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch, n = tensordict.batch_size, tensordict.batch_size.numel()
        if n != self.num_robots:
            raise ValueError(f"FleetTeacher has num_robots={self.num_robots}; the batch is {n}.")
        per_kind = []
        for kind in self.kinds:  # each kind of teacher once, on every robot
            kind.uncertainty_step(tensordict)
            per_kind.append(tensordict.get(keys.TEACHER_UNCERTAINTY).reshape(n).float().clone())
        own = torch.stack(per_kind)
        violated = None if self.violation_key is None else tensordict.get(self.violation_key, None)
        reset_left = self._carried(tensordict, keys.FLEET_RESET_LEFT)
        if violated is not None:
            reset_left = blocked_after(reset_left, violated.reshape(-1).bool(), self.reset_time)
        self._action_dim = tensordict.get(keys.LEARNER_ACTION).shape[-1]
        priority = score_robots(self, tensordict, own, reset_left)
        carried = (
            self._carried(tensordict, keys.FLEET_TEACHER),
            self._carried(tensordict, keys.FLEET_ATTENDED),
        )
        if self.live:
            step = self.live.step(priority, *carried, reset_left, min_time=self.min_time)
        else:
            step = fleet_step(
                priority,
                *carried,
                reset_left,
                num_teachers=self.num_teachers,
                min_time=self.min_time,
            )
        helped = (step.teacher >= 0) & ~step.idle
        kind = self.kind_of[step.teacher.clamp_min(0)]
        u = own[0] if len(self.kinds) == 1 else own.gather(0, kind.unsqueeze(0)).squeeze(0)
        u = torch.where(helped, u, torch.inf)
        col = (*batch, 1)
        for key, value in [
            (keys.TEACHER_UNCERTAINTY, u),
            (keys.FLEET_TEACHER, step.teacher),
            (keys.FLEET_ATTENDED, step.attended),
            (keys.FLEET_RESET_LEFT, step.reset_left),
            (keys.FLEET_IDLE, step.idle),
            (keys.FLEET_RESET_DONE, step.reset_done),
            (keys.FLEET_PRIORITY, priority),
        ]:
            tensordict.set(key, value.reshape(col))
        for hook in self._hooks:
            hook(step)
        return tensordict

    def _helped_kind(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Bool ``[n]``: a teacher attends the row and it does not idle; its teacher's kind."""
        teacher = tensordict.get(keys.FLEET_TEACHER).reshape(-1)
        helped = (teacher >= 0) & ~tensordict.get(keys.FLEET_IDLE).reshape(-1)
        return helped, self.kind_of[teacher.clamp_min(0)]

    def gate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B, 1]``: the attending teacher wants control (its kind's ``gate``)."""
        helped, kind = self._helped_kind(tensordict)
        out = torch.zeros_like(helped)
        for i, module in enumerate(self.kinds):
            if not callable(getattr(module, "gate", None)):
                raise TypeError(f"The fleet's teacher {type(module).__name__} has no gate().")
            wants = module.gate(tensordict).reshape(-1).bool()
            out = out | (wants & helped & (kind == i))
        return out.reshape(*tensordict.batch_size, 1)

    def action_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        rows = tensordict.reshape(-1)
        helped, kind = self._helped_kind(rows)
        like = torch.zeros(len(rows), self._action_dim or 1, device=helped.device)
        for i, module in enumerate(self.kinds):
            mask = helped & (kind == i)
            if not bool(mask.any()):
                continue
            every = bool(mask.all())
            part = module.action_step(rows if every else rows[mask]).get(keys.TEACHER_ACTION)
            like = like.to(part.dtype)
            like[mask] = part.reshape(like[mask].shape)
        return tensordict.set(keys.TEACHER_ACTION, like.reshape(*tensordict.batch_size, -1))
