"""gymnasium's CartPole-v1 with a scripted teacher, its fall as the safety violation and the
time limit reached (500 steps balanced) as the success.

* The env: ``CartPole-v1``, 2 actions (TorchRL's ``OneHot`` by default, a ``Categorical`` index
  with ``categorical_action_encoding=True``); ``num_envs > 1``: gymnasium's synchronous vector
  env (same-step autoreset).
* ``"out_of_bounds"``: the step on which the episode terminates (the pole beyond 12 degrees, or
  the cart beyond 2.4); ``("safety", "success")``: the step on which it is truncated at its
  500-step limit with the pole up.
* The teacher: push right where ``0.05 x + 0.2 x' + theta + 0.4 theta' > 0`` (a linear law
  written here: it balances 500 steps on every one of seeds 0-19 and keeps the cart within
  0.32 of the centre on 99% of its steps). It attends where the pole leans beyond 0.05 rad,
  swings faster than 0.6 rad/s, or the cart is beyond 1.0 from the centre.

Examples:
    >>> env = make_cart_pole_env()
    >>> td = make_cart_pole_teacher(env.action_spec)(env.reset())
    >>> td["teacher", "action"].shape
    torch.Size([2])
"""

from __future__ import annotations

import gymnasium as gym
import torch
from tensordict import TensorDictBase
from torchrl.data import TensorSpec
from torchrl.envs import GymEnv, GymWrapper, TransformedEnv

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_instance, check_int
from torchrl_upms.envs.step_flags import StepFlags
from torchrl_upms.modules.discrete_actions import DiscreteActions
from torchrl_upms.modules.teachers import GatedTeacher, with_teacher_state

ENV_ID = "CartPole-v1"
GAINS = (0.05, 0.2, 1.0, 0.4)  # x, x', theta, theta'
GATE_ANGLE = 0.05  # rad
GATE_SWING = 0.6  # rad/s
GATE_X = 1.0


def cart_pole_flags() -> StepFlags:
    """The fall as ``"out_of_bounds"``, the time limit reached as ``("safety", "success")``."""
    return StepFlags(
        {
            keys.OUT_OF_BOUNDS: lambda step: step.get(keys.TERMINATED),
            keys.SUCCESS: lambda step: step.get(keys.TRUNCATED) & ~step.get(keys.TERMINATED),
        }
    )


def make_cart_pole_env(
    num_envs: int = 1, categorical_action_encoding: bool = False
) -> TransformedEnv:
    """``CartPole-v1`` with its flags and the teacher's state (a module-level factory)."""
    check_int("num_envs", num_envs, low=1)
    check_bool("categorical_action_encoding", categorical_action_encoding)
    encoding = {"categorical_action_encoding": categorical_action_encoding}
    if num_envs == 1:
        base: GymEnv | GymWrapper = GymEnv(ENV_ID, **encoding)
    else:
        vector = gym.make_vec(
            ENV_ID,
            num_envs=num_envs,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
        )
        base = GymWrapper(vector, **encoding)
    return with_teacher_state(TransformedEnv(base, cart_pole_flags()))


def cart_pole_gate_ratio(tensordict: TensorDictBase) -> torch.Tensor:
    """``[*B, 1]``: how far toward the gate (1 at it)."""
    obs = tensordict.get(keys.OBSERVATION)
    parts = [obs[..., 2:3].abs() / GATE_ANGLE, obs[..., 3:4].abs() / GATE_SWING]
    return torch.stack([*parts, obs[..., 0:1].abs() / GATE_X], 0).amax(0)


def cart_pole_gate(tensordict: TensorDictBase) -> torch.Tensor:
    """Bool ``[*B, 1]``: the pole leans or swings, or the cart strays (module docstring)."""
    return cart_pole_gate_ratio(tensordict) >= 1.0


class CartPoleAction:
    """The linear law on every row, in the spec's encoding (vectorised)."""

    def __init__(self, action_spec: TensorSpec) -> None:
        check_instance("action_spec", action_spec, TensorSpec)
        discrete = DiscreteActions.from_spec(action_spec)
        if discrete is None or discrete.n != 2:
            raise ValueError(f"CartPole's teacher needs its 2-action spec, got {action_spec}.")
        self.discrete = discrete

    def __call__(self, tensordict: TensorDictBase) -> torch.Tensor:
        obs = tensordict.get(keys.OBSERVATION)
        gains = torch.tensor(GAINS, dtype=obs.dtype, device=obs.device)
        return self.discrete.encode(((obs * gains).sum(-1) > 0).long())


def make_cart_pole_teacher(
    action_spec: TensorSpec, *, sticky: bool = False, always: bool = False
) -> GatedTeacher:
    """The scripted teacher, gated (module docstring), in ``action_spec``'s encoding."""
    return GatedTeacher(
        CartPoleAction(action_spec),
        cart_pole_gate,
        sticky=sticky,
        always=always,
        in_keys=[keys.OBSERVATION],
        ratio=cart_pole_gate_ratio,
    )
