"""HumanMemory: what a simulated person carries from step to step, in the tensordict.

The gates and actions it has not acted on yet (its reaction and motor delays) and the steps
left in an attention lapse. TorchRL carries them like a recurrent state: the policy writes
them under ``"next"``, :meth:`HumanMemory.primer` declares them and resets them to zeros at
every reset (a fresh episode starts with a person who has seen nothing yet).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> memory = HumanMemory(action_dim=1, delay_steps=2)
    >>> td = TensorDict({("teacher", "human", "gate_history"): torch.zeros(1, 2, dtype=bool)}, [1])
    >>> seen = []
    >>> for now in (True, True, False):
    ...     seen.append(bool(memory.delayed_gate(td, torch.tensor([[now]]))))
    ...     _ = td.update(td.pop("next"))
    >>> seen
    [False, False, True]
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Unbounded
from torchrl.envs import TensorDictPrimer

from torchrl_upms import keys
from torchrl_upms.human.human_keys import ACTION_HISTORY, GATE_HISTORY, LAPSE_LEFT


class HumanMemory:
    """The carried state of a :class:`~torchrl_upms.human.simulated.SimulatedHuman`.

    Args:
        action_dim: the action's size.
        delay_steps: the gate's delay (steps of :data:`GATE_HISTORY`).
        action_delay_steps: the action's delay (steps of :data:`ACTION_HISTORY`).
        lapse_prob: per-step probability that a lapse starts (0: no lapse state).
        lapse_steps: how long a lapse lasts.
    """

    def __init__(
        self,
        action_dim: int,
        delay_steps: int = 0,
        action_delay_steps: int = 0,
        lapse_prob: float = 0.0,
        lapse_steps: int = 0,
    ) -> None:
        self.action_dim = action_dim
        self.delay_steps, self.action_delay_steps = delay_steps, action_delay_steps
        self.lapse_prob, self.lapse_steps = lapse_prob, lapse_steps

    def keys(self) -> list:
        """The keys carried (those the settings need)."""
        state = [GATE_HISTORY] if self.delay_steps else []
        state += [ACTION_HISTORY] if self.action_delay_steps else []
        return state + ([LAPSE_LEFT] if self.lapse_prob > 0 else [])

    def primer(self) -> TensorDictPrimer:
        """The transform declaring (and resetting to zeros) the carried keys."""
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

    @staticmethod
    def read(tensordict: TensorDictBase, key) -> torch.Tensor:
        """``tensordict[key]``, or a KeyError naming the primer to append."""
        value = tensordict.get(key, None)
        if value is None:
            raise KeyError(
                f"SimulatedHuman reads {key!r}, which is missing: append "
                "`human.make_tensordict_primer()` to the env."
            )
        return value

    def delayed_gate(self, tensordict: TensorDictBase, gate: torch.Tensor) -> torch.Tensor:
        """The gate of ``delay_steps`` ago ``[*B, 1]``; ``gate`` joins the history."""
        if not self.delay_steps:
            return gate
        gates = self.read(tensordict, GATE_HISTORY)  # oldest first: the one seen now is first
        tensordict.set(keys.next_key(GATE_HISTORY), torch.cat([gates[..., 1:], gate], -1))
        return gates[..., :1]

    def delayed_action(self, tensordict: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
        """The action of ``action_delay_steps`` ago ``[*B, A]``; ``action`` joins the history."""
        if not self.action_delay_steps:
            return action
        actions = self.read(tensordict, ACTION_HISTORY)
        later = torch.cat([actions[..., 1:, :], action.unsqueeze(-2)], -2)
        tensordict.set(keys.next_key(ACTION_HISTORY), later)
        return actions[..., 0, :]

    def lapsed(
        self, tensordict: TensorDictBase, like: torch.Tensor, generator: torch.Generator
    ) -> torch.Tensor:
        """Bool ``[*B, 1]``: rows in a lapse this step (one may start, drawn with
        ``generator``); the countdown moves on."""
        if not self.lapse_prob > 0:
            return torch.zeros_like(like)
        left = self.read(tensordict, LAPSE_LEFT)
        starts = torch.rand(left.shape, generator=generator) < self.lapse_prob
        left = torch.where((left == 0) & starts.to(left.device), self.lapse_steps, left)
        tensordict.set(keys.next_key(LAPSE_LEFT), (left - 1).clamp_min(0))
        return left > 0
