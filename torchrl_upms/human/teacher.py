"""HumanTeacher: a person at an input device as a lazy, gated teacher.

The paper's rule for a human teacher: ``U_T = 0`` while the takeover control is active and
``inf`` otherwise. The device is polled once per env step (in the uncertainty step, which the
mixing policy runs on every step); the action step maps the command of that poll onto the
env's action (:class:`~torchrl_upms.human.mapping.CommandMapping`) and runs only on the rows a
rule needs, so the person is counted as queried only where the rule asked (for HG-DAgger and
UPMS: where they drive). Takeover modes:

* ``"hold"`` (default): a dead-man's switch, active while held;
* ``"toggle"``: each press flips it.

While the device reports ``pause``, the step waits (polling, ``on_pause`` called each time);
``quit`` releases the takeover for good and calls the :meth:`HumanTeacher.on_quit` callbacks
(the trainer's :meth:`~torchrl_upms.trainers.trainer.InteractiveTrainer.request_stop`).

One person drives one robot: a batched env needs ``env_index`` (the robot they drive); the
other rows have ``U_T = inf`` and their actions come from ``others`` (e.g. the scripted
teacher), if given.

A person's command is a label only where they gave it: the teacher is an
:class:`~torchrl_upms.contracts.IntermittentTeacher`, and :meth:`HumanTeacher.gave_label`
marks the rows where they held the takeover. In the protocol's teacher-only episode 0 the
teacher acts on every step (no key: the mapping's no-key command, on the lane envs the
cruise speed straight ahead), but the trainer aggregates, and counts as interventions, only
the steps the person drove; the same holds under a rule that queries every row (DAgger).
The run never waits for the person: every episode has the same controls, and a step they
do not drive is simply not a demonstration.

TorchRL's collector calls the policy once when it is built (to learn its outputs): that call
polls the device too, so a run's recording starts with one poll before episode 0's steps,
and a replay consumes it the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.contracts import TakeoverTeacher
from torchrl_upms.human.human_keys import HUMAN_GATE, HUMAN_ROW
from torchrl_upms.human.input import InputDevice, InputState
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.modules.teachers import TeacherBase

TAKEOVER_MODES = ("hold", "toggle")
PAUSE_POLL_S = 1.0 / 30.0


class HumanTeacher(TeacherBase):
    """A person as a teacher: ``U_T`` 0 during takeover and ``inf`` otherwise.

    Args:
        device: an :class:`~torchrl_upms.human.input.InputDevice` (keyboard, gamepad, script).
        mapping: the command-to-action mapping.
        takeover: ``"hold"`` or ``"toggle"``.
        env_index: the row of a batched env the person drives (required when the batch has
            more than one row).
        others: the teacher of the other rows (a lazy teacher), or None.
        on_pause: called with the state on every poll while paused (e.g. the view's pause
            screen).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.human.input import InputState, ScriptedInput
        >>> device = ScriptedInput([InputState(), InputState((1.0, 0.0), takeover=True)])
        >>> teacher = HumanTeacher(device, CommandMapping.lane(cruise=0.5))
        >>> td = TensorDict({}, [1])
        >>> [teacher.uncertainty_step(td)["teacher", "uncertainty"].item() for _ in range(2)]
        [inf, 0.0]
        >>> teacher.action_step(td)["teacher", "action"]  # right: omega < 0
        tensor([[ 0.5000, -1.0000]])
        >>> u = torch.tensor([[[torch.inf], [0.0]]])  # released, then held
        >>> batch = TensorDict({("teacher", "uncertainty"): u}, [1, 2])
        >>> teacher.gave_label(batch)  # a collected [1 robot, 2 steps] batch
        tensor([[False,  True]])
    """

    def __init__(
        self,
        device: InputDevice,
        mapping: CommandMapping,
        *,
        takeover: str = "hold",
        env_index: int | None = None,
        others: TeacherBase | None = None,
        on_pause: Callable[[InputState], None] | None = None,
    ) -> None:
        super().__init__()
        if takeover not in TAKEOVER_MODES:
            raise ValueError(f"takeover={takeover!r} is not one of {TAKEOVER_MODES}.")
        if env_index is not None and (not isinstance(env_index, int) or env_index < 0):
            raise ValueError(f"env_index must be an int >= 0 or None, got {env_index!r}.")
        self.device, self.mapping, self.takeover = device, mapping, takeover
        self.env_index, self.others, self.on_pause = env_index, others, on_pause
        self.state = InputState()
        self.active = False
        self.quit_requested = False
        self.polls = 0
        self._quit_hooks: list[Callable[[], None]] = []
        other_keys = list(getattr(others, "in_keys", []) if others is not None else [])
        self.in_keys = other_keys
        if env_index is None:
            self.action_in_keys: list | None = []
        else:
            other_action = getattr(others, "action_in_keys", other_keys) if others else []
            self.action_in_keys = None if other_action is None else [HUMAN_ROW, *other_action]

    def gave_label(self, batch: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B]`` over a collected batch ``[*env batch, T]``: the person held the
        takeover (``U_T == 0`` on their row), or the row is another robot's (``others``)."""
        u = batch.get(keys.TEACHER_UNCERTAINTY).reshape(batch.batch_size)
        given = u == 0
        if self.env_index is None:
            return given
        robots = batch.batch_size[:-1]
        mine = torch.zeros(robots.numel(), dtype=torch.bool, device=u.device)
        mine[self.env_index] = True
        return given | ~mine.reshape(*robots, 1).expand(batch.batch_size)

    def on_quit(self, callback: Callable[[], None]) -> None:
        """Calls ``callback()`` once, when the person asks to stop."""
        self._quit_hooks.append(callback)

    # ------------------------------------------------------------------ input
    def poll(self) -> InputState:
        """Reads the device once (waiting while paused) and updates the takeover."""
        state = self.device.poll()
        while state.pause and not state.quit:
            if self.on_pause is not None:
                self.on_pause(state)
            time.sleep(PAUSE_POLL_S)
            state = self.device.poll()
        self.polls += 1
        if self.takeover == "hold":
            self.active = state.takeover
        elif state.presses % 2:
            self.active = not self.active
        if state.quit:
            self.active = False
            if not self.quit_requested:
                self.quit_requested = True
                for hook in self._quit_hooks:
                    hook()
        self.state = state
        return state

    def command_action(self) -> torch.Tensor:
        """The action ``[A]`` of the last poll's command."""
        return self.mapping(self.state.command)

    # ---------------------------------------------------------------- teacher
    def _human_rows(self, tensordict: TensorDictBase) -> torch.Tensor:
        batch = tensordict.batch_size
        n = batch.numel()
        if self.env_index is None:
            if n > 1:
                raise ValueError(
                    f"HumanTeacher: one person drives one robot, but the env's batch is "
                    f"{list(batch)}; pass env_index=<the robot to drive> (and others=<a teacher "
                    "for the rest>), or make the env with one robot."
                )
            return torch.ones(*batch, 1, dtype=torch.bool, device=tensordict.device)
        if self.env_index >= n:
            raise ValueError(
                f"HumanTeacher: env_index={self.env_index} but the batch has {n} rows."
            )
        rows = torch.zeros(n, dtype=torch.bool, device=tensordict.device)
        rows[self.env_index] = True
        return rows.reshape(*batch, 1)

    def uncertainty_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        human = self._human_rows(tensordict)
        self.poll()
        if self.others is not None:
            self.others.uncertainty_step(tensordict)
            u = tensordict.get(keys.TEACHER_UNCERTAINTY).float()
        else:
            u = torch.full(human.shape, torch.inf, device=human.device)
        mine = torch.tensor(0.0 if self.active else torch.inf, device=u.device)
        tensordict.set(keys.TEACHER_UNCERTAINTY, torch.where(human, mine, u))
        tensordict.set(HUMAN_GATE, human & self.active)
        if self.env_index is not None:
            tensordict.set(HUMAN_ROW, human)
        return tensordict

    def gate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Bool ``[*B, 1]``: the person holds the takeover (their row), or ``others`` wants
        control (the other rows)."""
        gate = tensordict.get(HUMAN_GATE, None)
        if gate is None:
            raise RuntimeError("HumanTeacher.gate() reads its uncertainty_step's decision.")
        if isinstance(self.others, TakeoverTeacher):
            human = tensordict.get(HUMAN_ROW)
            gate = gate | (self.others.gate(tensordict).reshape(gate.shape) & ~human)
        return gate

    def action_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        action = self.command_action().to(tensordict.device)
        if self.env_index is None:
            tensordict.set(keys.TEACHER_ACTION, action.expand(*batch, action.numel()).clone())
            return tensordict
        human = tensordict.get(HUMAN_ROW).reshape(batch)
        out = action.expand(*batch, action.numel()).clone()
        if bool((~human).any()):
            if self.others is None:
                raise ValueError(
                    f"The rule asked for teacher actions on {int((~human).sum())} rows the "
                    f"person does not drive (they drive env_index={self.env_index}); pass "
                    "others=<a teacher for the other robots>."
                )
            rest = self.others.action_step(tensordict[~human]).get(keys.TEACHER_ACTION)
            out[~human] = rest.to(out.dtype)
        tensordict.set(keys.TEACHER_ACTION, out)
        return tensordict
