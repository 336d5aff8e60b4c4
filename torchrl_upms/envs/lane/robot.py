"""The Duckietown robot's differential-drive kinematics, in DuckietownEnv's action units.

An action is ``(v, omega)`` in ``[-1, 1]``: a forward speed ``v * max_speed`` (m/s; 1.2, the
simulator's robot speed) and a yaw rate ``omega * max_yaw_rate`` (rad/s, ``2 pi``; positive
turns left). Each wheel's speed ``v_fwd -+ yaw * 0.102 / 2`` is clipped to ``+-max_speed``, and
the pose is integrated at the midpoint heading over ``dt``.

Examples:
    >>> import torch
    >>> pos, angle, speed = differential_drive(
    ...     torch.zeros(1, 2), torch.zeros(1), torch.tensor([[0.5, 0.0]]), dt=1.0
    ... )
    >>> pos, speed
    (tensor([[0.6000, 0.0000]]), tensor([0.6000]))
"""

from __future__ import annotations

import math

import torch

from torchrl_upms.envs.lane.maps.heading import heading_vector, wrap_angle

MAX_SPEED = 1.2  # m/s at v = 1 (and the wheel speed limit)
MAX_YAW_RATE = 2 * math.pi  # rad/s at omega = 1
WHEEL_DIST = 0.102  # m between the wheels


def differential_drive(
    pos: torch.Tensor,
    angle: torch.Tensor,
    action: torch.Tensor,
    *,
    dt: float,
    max_speed: float = MAX_SPEED,
    max_yaw_rate: float = MAX_YAW_RATE,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One step of every robot: ``(pos [N, 2], angle [N], speed [N])`` after ``action [N, 2]``."""
    v_cmd = action[:, 0] * max_speed
    w_cmd = action[:, 1] * max_yaw_rate
    half = w_cmd * WHEEL_DIST / 2
    left = (v_cmd - half).clamp(-max_speed, max_speed)
    right = (v_cmd + half).clamp(-max_speed, max_speed)
    v, w = (left + right) / 2, (right - left) / WHEEL_DIST
    mid = angle + w * dt / 2
    pos = pos + (v * dt).unsqueeze(-1) * heading_vector(mid)
    return pos, wrap_angle(angle + w * dt), v


def checked_action(action: torch.Tensor) -> torch.Tensor:
    """``action`` clipped to ``[-1, 1]``, or a ``ValueError`` naming the robots whose action is
    NaN (clipping would carry NaN into the pose, and the robot would read as off the road)."""
    nan = torch.isnan(action)
    if bool(nan.any()):
        rows = nan.reshape(-1, action.shape[-1]).any(-1).nonzero().flatten()
        raise ValueError(f"'action' is NaN for robots {rows.tolist()}.")
    return action.clamp(-1.0, 1.0)
