"""SimulatedHuman: a scripted gated teacher given a person's flaws, for benchmarks without one.

A script never reacts late, never shakes and never looks away; the paper's human teacher did
all three (its supervised and AggreVaTe runs left the road, a script's never do). This wrapper
gives any gated teacher (a :class:`~torchrl_upms.contracts.TakeoverTeacher` with a lazy action
step, e.g. :class:`~torchrl_upms.teachers.GatedTeacher`) three of them:

* **a reaction delay** of ``delay_steps``: it takes over (and lets go) at step ``t`` where the
  script's gate said so at ``t - delay_steps``: the time a person needs to notice the robot
  drifting and press the button. The sticky hold (keep control while in control) is a
  present-tense decision and is not delayed;
* **a motor delay** of ``action_delay_steps`` (default 0): its command at ``t`` is the script's
  at ``t - action_delay_steps``. A person steering continuously anticipates, so the lag of a
  skilled driver's steering is much shorter than their reaction time; a pure-pursuit script
  fed a 0.3 s old pose oscillates off the road on its own;
* **action noise**: Gaussian, ``noise_std`` in action units per dimension, clipped to the
  action spec's bounds when one is given;
* **attention lapses**: on every step a row not in a lapse starts one with probability
  ``lapse_prob``; for ``lapse_steps`` steps it neither takes over nor attends (``U_T = inf``).

The history lives in the tensordict, carried by TorchRL from step to step like a recurrent
state (:meth:`SimulatedHuman.make_tensordict_primer`, reset at every reset: a fresh episode
starts with a human who has seen nothing yet), so it works in process and Ray workers too.
Noise and lapses are drawn from the wrapper's own seeded generator: the same seed gives the
same run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded, TensorSpec, Unbounded
from torchrl.envs import TensorDictPrimer

from torchrl_upms import keys
from torchrl_upms.contracts import LazyTeacher, TakeoverTeacher
from torchrl_upms.human.human_keys import (
    ACTION_HISTORY,
    GATE_HISTORY,
    HUMAN_ACTION,
    HUMAN_GATE,
    LAPSE_LEFT,
)
from torchrl_upms.mixing.query import select_rows
from torchrl_upms.teachers import TeacherBase


def delay_in_steps(seconds: float, frame_rate: float) -> int:
    """A reaction delay in seconds as whole env steps at ``frame_rate`` (rounded).

    Examples:
        >>> delay_in_steps(0.3, 30.0), delay_in_steps(0.0, 30.0)
        (9, 0)
    """
    if not seconds >= 0 or seconds == float("inf"):
        raise ValueError(
            f"The reaction delay must be a finite number of seconds >= 0, got {seconds}."
        )
    if not frame_rate > 0 or frame_rate == float("inf"):
        raise ValueError(f"frame_rate must be a finite number > 0, got {frame_rate}.")
    return int(round(seconds * frame_rate))


@dataclass
class HumanFlaws:
    """A simulated person's flaws in wall-clock units (converted at the env's frame rate).

    The defaults are a plausible attentive driver: 0.3 s to react to a drift, steering that
    lags 0.1 s, a small tremor, one second of looking away about once a minute.
    """

    reaction_delay: float = field(default=0.3, metadata={"help": "s to notice and take over"})
    motor_delay: float = field(default=0.1, metadata={"help": "s of lag of the steering"})
    action_noise: float = field(default=0.05, metadata={"help": "action noise std, action units"})
    lapses_per_minute: float = field(default=1.0, metadata={"help": "attention lapses a minute"})
    lapse_duration: float = field(default=1.0, metadata={"help": "s each lapse lasts"})

    def __post_init__(self) -> None:
        for name in (
            "reaction_delay",
            "motor_delay",
            "action_noise",
            "lapses_per_minute",
            "lapse_duration",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0 <= value < float("inf")):
                raise ValueError(f"HumanFlaws.{name} must be finite and >= 0, got {value!r}.")


class SimulatedHuman(TeacherBase):
    """A gated teacher with a reaction delay, action noise and attention lapses.

    Args:
        teacher: the script (``gate()``, ``action_step()``; ``sticky`` and ``in_keys`` read
            when present), e.g. :class:`~torchrl_upms.envs.PurePursuitTeacher`.
        action_dim: the action's size.
        delay_steps: the reaction delay of the takeover decision, env steps
            (:func:`delay_in_steps` converts seconds).
        action_delay_steps: the delay of the commanded action, env steps.
        noise_std: Gaussian action noise, action units.
        lapse_prob: per-step probability that a lapse starts.
        lapse_steps: how long a lapse lasts, steps.
        action_spec: bounds the noisy action is clipped to (a ``Bounded`` spec), or None.
        seed: seeds the noise and lapse generator.

    The env needs :meth:`make_tensordict_primer` (``env.append_transform(...)``) when
    ``delay_steps > 0`` or ``lapse_prob > 0``, and, for the sticky hold,
    :func:`~torchrl_upms.teachers.teacher_state_primer` (every env of the library has it).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_upms.teachers import GatedTeacher
        >>> script = GatedTeacher(lambda td: -td["observation"], lambda td: td["observation"] > 0,
        ...                       sticky=False)
        >>> human = SimulatedHuman(script, action_dim=1, delay_steps=2)
        >>> td = TensorDict({"observation": torch.ones(1, 1),
        ...                  ("teacher", "human", "gate_history"): torch.zeros(1, 2, dtype=bool),
        ...                  ("teacher", "human", "action_history"): torch.zeros(1, 2, 1)}, [1])
        >>> gates = []
        >>> for _ in range(4):  # the script wants control from step 0; the human sees it at 2
        ...     _ = human.uncertainty_step(td)
        ...     gates.append(bool(human.gate(td)))
        ...     _ = td.update(td.pop("next"))  # what TorchRL's step_mdp does between steps
        >>> gates
        [False, False, True, True]
    """

    def __init__(
        self,
        teacher: TeacherBase,
        *,
        action_dim: int,
        delay_steps: int = 0,
        action_delay_steps: int = 0,
        noise_std: float = 0.0,
        lapse_prob: float = 0.0,
        lapse_steps: int = 0,
        action_spec: TensorSpec | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if not (isinstance(teacher, TakeoverTeacher) and isinstance(teacher, LazyTeacher)):
            raise TypeError(
                f"SimulatedHuman wraps a gated teacher (gate(), uncertainty_step(), "
                f"action_step()), got {type(teacher).__name__}."
            )
        checks = {
            "action_dim": (action_dim, isinstance(action_dim, int) and action_dim >= 1),
            "delay_steps": (delay_steps, isinstance(delay_steps, int) and delay_steps >= 0),
            "action_delay_steps": (
                action_delay_steps,
                isinstance(action_delay_steps, int) and action_delay_steps >= 0,
            ),
            "noise_std": (noise_std, noise_std >= 0 and noise_std < float("inf")),
            "lapse_prob": (lapse_prob, 0 <= lapse_prob <= 1),
            "lapse_steps": (lapse_steps, isinstance(lapse_steps, int) and lapse_steps >= 0),
        }
        for name, (value, ok) in checks.items():
            if not ok:  # NaN fails every comparison, so it lands here too
                raise ValueError(f"SimulatedHuman: {name}={value!r} is out of range.")
        if lapse_prob > 0 and lapse_steps == 0:
            raise ValueError("SimulatedHuman: lapse_prob > 0 needs lapse_steps >= 1.")
        self.teacher = teacher
        self.action_dim = action_dim
        self.delay_steps, self.action_delay_steps = delay_steps, action_delay_steps
        self.noise_std = float(noise_std)
        self.lapse_prob, self.lapse_steps = float(lapse_prob), lapse_steps
        self.sticky = bool(getattr(teacher, "sticky", False))
        self.low = self.high = None
        if isinstance(action_spec, Bounded):
            self.low, self.high = action_spec.space.low, action_spec.space.high
        self.generator = torch.Generator().manual_seed(int(seed))
        self._script_keys = getattr(teacher, "action_in_keys", None)
        in_keys = list(getattr(teacher, "in_keys", []))
        for key in self._state_keys():
            in_keys.append(key)
        if self.sticky and keys.TEACHER_IN_CONTROL not in in_keys:
            in_keys.append(keys.TEACHER_IN_CONTROL)
        self.in_keys = in_keys
        self.action_in_keys = [HUMAN_ACTION]

    def get_extra_state(self) -> dict:
        """The noise and lapse generator's state: a checkpoint restores it (``state_dict``),
        so a resumed run draws what the uninterrupted one would have."""
        return {"generator": self.generator.get_state()}

    def set_extra_state(self, state: dict) -> None:
        self.generator.set_state(state["generator"])

    def _state_keys(self) -> list:
        state = [GATE_HISTORY] if self.delay_steps else []
        state += [ACTION_HISTORY] if self.action_delay_steps else []
        return state + ([LAPSE_LEFT] if self.lapse_prob > 0 else [])

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """The transform declaring (and resetting to zeros) the carried history.

        Examples:
            >>> from torchrl.envs import GymEnv, TransformedEnv
            >>> from torchrl_upms.teachers import GatedTeacher
            >>> script = GatedTeacher(lambda td: td["observation"][..., :1],
            ...                       lambda td: td["observation"][..., :1] > 0, sticky=False)
            >>> human = SimulatedHuman(script, action_dim=1, action_delay_steps=3)
            >>> env = TransformedEnv(GymEnv("Pendulum-v1"), human.make_tensordict_primer())
            >>> env.reset()["teacher", "human", "action_history"].shape
            torch.Size([3, 1])
        """
        d, m, a = self.delay_steps, self.action_delay_steps, self.action_dim
        specs = {}
        if d:
            specs[GATE_HISTORY] = Binary(n=d, shape=(d,), dtype=torch.bool)
        if m:
            specs[ACTION_HISTORY] = Unbounded(shape=(m, a), dtype=torch.float32)
        if self.lapse_prob > 0:
            specs[LAPSE_LEFT] = Unbounded(shape=(1,), dtype=torch.int64)
        if not specs:
            raise ValueError("This SimulatedHuman carries no state (no delay, no lapses).")
        return TensorDictPrimer(specs, default_value=0, expand_specs=True)

    def _read(self, tensordict: TensorDictBase, key) -> torch.Tensor:
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"SimulatedHuman reads {key!r}, which is missing: append "
                "`human.make_tensordict_primer()` to the env."
            )
        return value

    def _script_now(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """The script's gate ``[*B, 1]`` and action ``[*B, A]`` on this step's rows."""
        batch = tensordict.batch_size
        gate = self.teacher.gate(tensordict).reshape(*batch, 1).bool()
        rows = select_rows(tensordict, self._script_keys, torch.ones(batch, dtype=torch.bool))
        action = self.teacher.action_step(rows.reshape(-1)).get(keys.TEACHER_ACTION)
        return gate, action.reshape(*batch, self.action_dim).float()

    def uncertainty_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        gate, action = self._script_now(tensordict)
        if self.delay_steps:  # oldest first: the one seen now is the first
            gates = self._read(tensordict, GATE_HISTORY)
            tensordict.set(keys.next_key(GATE_HISTORY), torch.cat([gates[..., 1:], gate], -1))
            gate = gates[..., :1]
        if self.action_delay_steps:
            actions = self._read(tensordict, ACTION_HISTORY)
            later = torch.cat([actions[..., 1:, :], action.unsqueeze(-2)], -2)
            tensordict.set(keys.next_key(ACTION_HISTORY), later)
            action = actions[..., 0, :]
        if self.lapse_prob > 0:
            left = self._read(tensordict, LAPSE_LEFT)
            starts = torch.rand(left.shape, generator=self.generator) < self.lapse_prob
            left = torch.where((left == 0) & starts.to(left.device), self.lapse_steps, left)
            lapsed = left > 0
            tensordict.set(keys.next_key(LAPSE_LEFT), (left - 1).clamp_min(0))
        else:
            lapsed = torch.zeros_like(gate)
        if self.noise_std > 0:
            noise = torch.randn(action.shape, generator=self.generator).to(action.device)
            action = action + self.noise_std * noise
        if self.low is not None:
            action = action.clamp(self.low.to(action), self.high.to(action))
        attend = gate
        if self.sticky:
            attend = (
                attend | self._read(tensordict, keys.TEACHER_IN_CONTROL).reshape(*batch, 1).bool()
            )
        gate, attend = gate & ~lapsed, attend & ~lapsed
        tensordict.set(HUMAN_ACTION, action)
        tensordict.set(HUMAN_GATE, gate)
        tensordict.set(keys.TEACHER_UNCERTAINTY, torch.where(attend, 0.0, torch.inf))
        return tensordict

    def gate(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Where the (late, possibly lapsing) human wants control: bool ``[*B, 1]``. Reads
        what :meth:`uncertainty_step` decided on this row."""
        gate = tensordict.get(HUMAN_GATE, None)
        if gate is None:
            raise RuntimeError("SimulatedHuman.gate() reads its uncertainty_step's decision.")
        return gate

    def action_step(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(keys.TEACHER_ACTION, self._read(tensordict, HUMAN_ACTION))
        return tensordict

    @classmethod
    def from_flaws(
        cls,
        teacher: TeacherBase,
        flaws: HumanFlaws,
        *,
        frame_rate: float,
        action_spec: TensorSpec,
        seed: int = 0,
    ) -> SimulatedHuman:
        """A simulated human with ``flaws`` on an env stepping ``frame_rate`` times a second.

        Examples:
            >>> from torchrl.data import Bounded
            >>> from torchrl_upms.teachers import GatedTeacher
            >>> obs = lambda td: td["observation"]
            >>> script = GatedTeacher(obs, lambda td: obs(td) > 0)
            >>> human = SimulatedHuman.from_flaws(script, HumanFlaws(), frame_rate=30.0,
            ...                                   action_spec=Bounded(-1.0, 1.0, shape=(2,)))
            >>> human.delay_steps, human.action_delay_steps, human.lapse_steps
            (9, 3, 30)
        """
        lapse_steps = delay_in_steps(flaws.lapse_duration, frame_rate)
        lapse_prob = flaws.lapses_per_minute / (60.0 * frame_rate) if lapse_steps else 0.0
        return cls(
            teacher,
            action_dim=int(action_spec.shape[-1]),
            delay_steps=delay_in_steps(flaws.reaction_delay, frame_rate),
            action_delay_steps=delay_in_steps(flaws.motor_delay, frame_rate),
            noise_std=flaws.action_noise,
            lapse_prob=min(lapse_prob, 1.0),
            lapse_steps=lapse_steps,
            action_spec=action_spec,
            seed=seed,
        )
