"""A scripted teacher for gymnasium's ``Pendulum-v1`` (energy swing-up, then PD at the top).

``Pendulum-v1`` obeys ``theta'' = 15 sin(theta) + 3 u`` (g = 10, m = l = 1) with ``theta = 0``
upright and torque ``u`` in ``[-2, 2]``. With ``E = theta'^2 / 2 + 15 (cos(theta) - 1)`` (0 at
the upright rest), ``dE/dt = 3 u theta'``, so ``u = clip(-k E theta')`` pumps energy in until
the pole is near the top, where a PD law ``u = -10 theta - 2 theta'`` catches and holds it.

The teacher attends (``U_T = 0``) while the pole is far from upright (``|theta| > 0.4``) or
moving fast (``|theta'| > 1.5``): the gate a human would use to catch a falling pole.
"""

from __future__ import annotations

import gymnasium as gym
import torch
from tensordict import TensorDictBase
from torchrl.envs import GymEnv, GymWrapper, TransformedEnv

from torchrl_upms import keys
from torchrl_upms.checks import check_bool, check_int
from torchrl_upms.modules.teachers import GatedTeacher, with_teacher_state

ENV_ID = "Pendulum-v1"
CATCH_ANGLE = 0.6  # rad: below it, PD; above it, energy pumping
GATE_ANGLE = 0.4  # rad: the teacher attends beyond it
GATE_SPEED = 1.5  # rad/s: ... or beyond this angular speed


def _angle_speed(observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    theta = torch.atan2(observation[..., 1:2], observation[..., 0:1])
    return theta, observation[..., 2:3]


def pendulum_teacher_action(tensordict: TensorDictBase) -> torch.Tensor:
    """The teacher's torque ``[*B, 1]`` from ``"observation"`` = ``[cos, sin, theta_dot]``."""
    theta, speed = _angle_speed(tensordict.get(keys.OBSERVATION))
    energy = 0.5 * speed**2 + 15.0 * (torch.cos(theta) - 1.0)
    pump = -0.5 * energy * speed
    # At rest at the bottom (E < 0, speed = 0) pumping gives 0: kick it.
    pump = torch.where(speed.abs() < 1e-3, torch.full_like(pump, 1.0), pump)
    catch = -10.0 * theta - 2.0 * speed
    torque = torch.where(theta.abs() < CATCH_ANGLE, catch, pump)
    return torque.clamp(-2.0, 2.0)


def pendulum_should_intervene(tensordict: TensorDictBase) -> torch.Tensor:
    """Bool ``[*B, 1]``: the pole is far from upright or moving fast."""
    theta, speed = _angle_speed(tensordict.get(keys.OBSERVATION))
    return (theta.abs() > GATE_ANGLE) | (speed.abs() > GATE_SPEED)


def pendulum_gate_ratio(tensordict: TensorDictBase) -> torch.Tensor:
    """``[*B, 1]``: how far toward the gate (1 at ``GATE_ANGLE`` or ``GATE_SPEED``)."""
    theta, speed = _angle_speed(tensordict.get(keys.OBSERVATION))
    return torch.maximum(theta.abs() / GATE_ANGLE, speed.abs() / GATE_SPEED)


def make_pendulum_teacher(*, sticky: bool = False) -> GatedTeacher:
    """A :class:`~torchrl_upms.modules.teachers.GatedTeacher` for ``Pendulum-v1``.

    Examples:
        >>> from torchrl.envs import GymEnv
        >>> teacher = make_pendulum_teacher()
        >>> td = teacher(GymEnv("Pendulum-v1").reset())
        >>> td["teacher", "action"].shape
        torch.Size([1])
    """
    check_bool("sticky", sticky)
    return GatedTeacher(
        pendulum_teacher_action,
        pendulum_should_intervene,
        sticky=sticky,
        in_keys=[keys.OBSERVATION],
        ratio=pendulum_gate_ratio,
    )


def make_pendulum_base(num_envs: int = 1, **kwargs) -> GymEnv | GymWrapper:
    """``Pendulum-v1`` as TorchRL's gymnasium wrapper, without the teacher's state.

    ``num_envs > 1`` wraps gymnasium's synchronous vector env (``gym.make_vec``, same-step
    autoreset): one TorchRL env of batch ``[num_envs]`` stepped in one call; its robot ``i`` is
    seeded ``seed + i`` by ``set_seed(seed)``. A module-level factory (for Ray actors:
    :class:`~torchrl_upms.envs.ray_batched.RayBatchedEnv`).

    Examples:
        >>> make_pendulum_base(num_envs=2).batch_size
        torch.Size([2])
    """
    check_int("num_envs", num_envs, low=1)
    if num_envs == 1:
        return GymEnv(ENV_ID, **kwargs)
    vector = gym.make_vec(
        ENV_ID,
        num_envs=num_envs,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP},
    )
    return GymWrapper(vector, **kwargs)


def make_pendulum_env(num_envs: int = 1, **kwargs) -> TransformedEnv:
    """:func:`make_pendulum_base` with
    :func:`~torchrl_upms.modules.teachers.teacher_state_primer`.

    A module-level factory, so it can be handed to multi-process and Ray collectors (with
    arguments through ``functools.partial``).

    Examples:
        >>> env = make_pendulum_env()
        >>> env.reset()["teacher", "in_control"].shape
        torch.Size([1])
        >>> make_pendulum_env(num_envs=4).batch_size
        torch.Size([4])
    """
    return with_teacher_state(make_pendulum_base(num_envs, **kwargs))
