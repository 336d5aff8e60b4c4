"""Live slots: teachers of a fleet whose robot a person chooses, not the allocation.

A :class:`~torchrl_upms.fleet.teacher.FleetTeacher` made with ``live_slots`` leaves those
teacher ids out of its automatic allocation: a live slot attends the robot its person asked
for, until they release it. Their requests (:meth:`LiveSlots.request`, :meth:`LiveSlots.release`,
:meth:`LiveSlots.reset`) wait until the next allocation step, which applies them first, in the
order asked, as tensor ops over the fleet (a loop over the live slots, never over robots):

* ``request(slot, robot)`` sends the slot to ``robot``; ``robot=None`` to the top of the queue:
  the robot of highest priority that no teacher attended on the previous step (those that want
  no teacher, at ``-inf``, after the others, the lowest number first: asked again and again, it
  walks on through the fleet; with every robot attended, the slot stays where it is). A
  scripted teacher on that robot leaves it
  (its ``t_T`` does not hold a person off), and a robot another live slot attends is not taken.
  The person leaves their previous robot at once: ``t_T`` binds the scripted teachers only (it
  models the cost of switching, which a person who chooses to switch pays anyway).
* ``release(slot)`` frees the slot's robot at once, and the allocation may send a scripted
  teacher there on that same step. The slot attends nothing until its next request: the
  allocation never gives a person a robot they did not ask for (they would lose the robot they
  are looking at to a priority they cannot see change).
* ``reset(slot)``: the person performs the hard reset of the robot they attend, if it waits for
  one: from that step on it counts down its ``t_R`` steps while the slot stays there (a robot a
  live slot attends without this request keeps the steps it owes, idling). On a robot that
  waits for none, the request does nothing.

The scripted teachers are allocated among themselves as :func:`~torchrl_upms.fleet.allocation.
fleet_step` does, on the robots the live slots leave them.

Examples:
    >>> import torch
    >>> live = LiveSlots([0], num_teachers=2, num_robots=3)
    >>> live.request(0, 2)
    >>> none, zero = torch.full((3,), -1), torch.zeros(3, dtype=torch.long)
    >>> step = live.step(torch.tensor([0.9, 0.1, 0.5]), none, zero, zero, min_time=5)
    >>> step.teacher.tolist()  # the person on robot 2, the script on the top robot left
    [1, -1, 0]
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from torchrl_upms import keys
from torchrl_upms.checks import check_int
from torchrl_upms.fleet.allocation import FleetStep, allocate

NONE = float("-inf")


def top_of_queue(priority: torch.Tensor, free: torch.Tensor) -> int | None:
    """The robot of highest priority among the ``free`` ones (bool ``[N]``), those wanting no
    teacher (``-inf``) last, ties to the lowest number; None when none is free.

    Examples:
        >>> import torch
        >>> inf = float("inf")
        >>> top_of_queue(torch.tensor([-inf, 0.2, inf, -inf]), torch.tensor([1, 1, 0, 1]) > 0)
        1
        >>> top_of_queue(torch.tensor([-inf, 0.2, -inf]), torch.tensor([0, 0, 1]) > 0)
        2
    """
    if not bool(free.any()):
        return None
    big = torch.finfo(torch.float32).max
    score = priority.float().nan_to_num(posinf=big, neginf=-big)
    return int(torch.where(free, score, float("-inf")).argmax())


class LiveSlots:
    """The live slots of a fleet and their persons' requests (module docstring).

    Args:
        slots: the teacher ids ``[0, M)`` a person holds (distinct).
        num_teachers: ``M``.
        num_robots: ``N``.
    """

    def __init__(self, slots: Sequence[int], num_teachers: int, num_robots: int) -> None:
        slots = list(slots)
        for i, slot in enumerate(slots):
            check_int(f"live_slots[{i}]", slot, low=0)
            if slot >= num_teachers:
                raise ValueError(
                    f"live_slots[{i}] = {slot} is not a teacher of the fleet (M = {num_teachers})."
                )
        if len(set(slots)) != len(slots):
            raise ValueError(f"live_slots repeats a teacher: {slots}.")
        self.slots, self.num_teachers, self.num_robots = tuple(slots), num_teachers, num_robots
        self.pending: list[tuple[int, str, int | None]] = []  # (slot, request, robot)
        self.resetting: dict[int, int] = {}  # slot -> the robot whose reset its person performs
        live = torch.zeros(num_teachers + 1, dtype=torch.bool)
        live[torch.tensor(self.slots, dtype=torch.long) + 1] = True
        self.is_live = live  # indexed by teacher + 1 (0: none)
        scripted = (~live[1:]).nonzero().squeeze(1)
        compact = torch.full((num_teachers + 1,), -1, dtype=torch.long)
        compact[scripted + 1] = torch.arange(len(scripted))
        self.compact, self.scripted = compact, scripted  # teacher + 1 -> scripted rank
        self.ids = torch.cat([scripted, torch.tensor([-1])])  # scripted rank -> id (-1 -> -1)

    def __bool__(self) -> bool:
        return bool(self.slots)

    # --------------------------------------------------------------- requests
    def _check_slot(self, slot: int) -> int:
        check_int("slot", slot, low=0)
        if slot not in self.slots:
            live = list(self.slots) or "none"
            raise ValueError(f"slot={slot} is not a live slot of the fleet (live slots: {live}).")
        return slot

    def request(self, slot: int, robot: int | None = None) -> None:
        """Sends ``slot`` to ``robot`` (None: the top of the queue) at the next step."""
        self._check_slot(slot)
        if robot is not None:
            check_int("robot", robot, low=0)
            if robot >= self.num_robots:
                raise ValueError(
                    f"robot={robot} is out of range: the fleet has {self.num_robots} robots "
                    f"(0 to {self.num_robots - 1})."
                )
        self.pending.append((slot, "request", robot))

    def release(self, slot: int) -> None:
        """Frees ``slot``'s robot at the next step."""
        self.pending.append((self._check_slot(slot), "release", None))

    def reset(self, slot: int) -> None:
        """Starts the hard reset of ``slot``'s robot at the next step (if it waits for one)."""
        self.pending.append((self._check_slot(slot), "reset", None))

    # ------------------------------------------------------------------ step
    def _targets(self, priority, teacher, blocked) -> torch.Tensor:
        """The live slot attending each robot on this step, int64 ``[N]`` (-1: none)."""
        live = self.is_live.to(teacher.device)[teacher + 1]
        target = torch.where(live, teacher, torch.full_like(teacher, -1))
        pending, self.pending = self.pending, []
        for slot, kind, robot in pending:  # in the order asked
            if kind == "release":
                target = torch.where(target == slot, -1, target)
            elif kind == "request":
                if robot is None:
                    robot = top_of_queue(priority, (teacher < 0) & (target < 0))
                    if robot is None:  # every robot is attended
                        continue
                if int(target[robot]) not in (-1, slot):  # another person's robot
                    continue
                target = torch.where(target == slot, -1, target)
                target[robot] = slot
            elif kind == "reset":
                mine = (target == slot) & blocked
                if bool(mine.any()):
                    self.resetting[slot] = int(mine.nonzero()[0, 0])
        # A reset goes on while its person stays on the robot and the robot waits.
        self.resetting = {
            s: r for s, r in self.resetting.items() if int(target[r]) == s and bool(blocked[r])
        }
        return target

    def step(
        self,
        priority: torch.Tensor,
        teacher: torch.Tensor,
        attended: torch.Tensor,
        reset_left: torch.Tensor,
        *,
        min_time: int,
    ) -> FleetStep:
        """One allocation step (``fleet_step``'s arguments): the requests first, then the
        scripted teachers on the robots left."""
        blocked = reset_left > 0
        target = self._targets(priority, teacher, blocked)
        held = target >= 0
        compact = self.compact.to(teacher.device)
        scripted_teacher = torch.where(held, -1, compact[teacher + 1])
        scripted = allocate(
            torch.where(held, NONE, priority),
            scripted_teacher,
            attended,
            blocked,
            num_teachers=len(self.scripted),
            min_time=min_time,
        )
        new = self.ids.to(teacher.device)[scripted]  # back to the fleet's ids (-1: none)
        new = torch.where(held, target, new)
        on = new >= 0
        kept = on & (new == teacher)
        spent = torch.where(kept, attended, torch.zeros_like(attended)) + on.long()
        counting = on & blocked & ~held
        for robot in self.resetting.values():
            counting[robot] = True
        left = torch.where(counting, reset_left - 1, reset_left).clamp_min(0)
        done = counting & (left == 0)
        self.resetting = {s: r for s, r in self.resetting.items() if not bool(done[r])}
        return FleetStep(new, spent, left, blocked, done)


def given_labels(kinds: Sequence, kind_of: torch.Tensor, batch) -> torch.Tensor:
    """Bool ``[*B]`` over a collected fleet batch: False where no teacher attends the row or
    its robot idles for a reset (the action there is no teacher's), and where the row's teacher
    is of a kind whose action is a label only where it gave one (a person: ``gave_label``) and
    it gave none; True elsewhere (a script's every action is a label)."""
    teacher = batch.get(keys.FLEET_TEACHER).reshape(batch.batch_size)
    kind = kind_of.to(teacher.device)[teacher.clamp_min(0)]
    idle = batch.get(keys.FLEET_IDLE, None)
    out = teacher >= 0
    if idle is not None:
        out = out & ~idle.reshape(batch.batch_size).to(out.device)
    for i, module in enumerate(kinds):
        if callable(getattr(module, "gave_label", None)):
            mine = (teacher >= 0) & (kind == i)
            given = module.gave_label(batch).reshape(batch.batch_size).to(out.device)
            out = torch.where(mine, out & given, out)
    return out
