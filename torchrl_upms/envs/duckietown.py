"""The real Duckietown simulator as a TorchRL env with LaneFollowingEnv's keys.

``DuckietownSimEnv`` is a :class:`~torchrl_upms.envs.lane_following.LaneFollowingEnv` whose
dynamics, camera and reward come from ``gym_duckietown``'s ``DuckietownEnv`` (one simulator per
env; stack several with ``SerialEnv``/``ParallelEnv``). Everything measured on the pose -
``("lane", "pose")``, ``("lane", "route")``, ``"penalty"``, progress - uses the built-in map
geometry, which matches the simulator's own lane geometry (see ``tests/test_maps.py``), so the
keys mean exactly what they mean on LaneFollowingEnv. ``"out_of_bounds"`` is the simulator's
invalid-pose check (which also counts collisions with map objects). The reward is the
simulator's (on udem1 it is negative near roadside objects even when driving well: penalties
come from the lane pose, not from it).

Needs the ``duckietown`` extra (numpy < 2, its own venv). Rendering is headless when
``DISPLAY`` is unset (EGL). The numpy >= 1.24 incompatibility is handled by
:func:`~torchrl_upms.envs.duckietown_compat.apply_numpy_shim`.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from torchrl_upms.envs.duckietown_compat import apply_numpy_shim
from torchrl_upms.envs.lane_following import LaneFollowingEnv
from torchrl_upms.envs.teachers import PurePursuitTeacher

SIM_CAMERA = (120, 160)  # the simulator renders at this size; the learner sees camera_size
YAW_GAIN = 4.0  # omega = 1 asks the simulator for angle 4 (its dynamics turn ~0.42 rad/s per unit)
# Measured on the simulator (udem1, straight drive, steady state after 20 steps at 30 frames/s):
SIM_SPEED_PER_V = 0.683  # m/s per unit of v (v = 0.3 -> 0.205 m/s; v = 0.5 -> 0.341 m/s)
SIM_YAW_PER_ANGLE = 0.42  # rad/s per unit of the simulator's angle command at v = 0.3
SIM_TEACHER_SPEED = 0.3  # v of the pure-pursuit teacher: 0 out-of-bounds from 5 starts (v = 0.5: 3)


class DuckietownSimEnv(LaneFollowingEnv):
    """One Duckietown simulator behind LaneFollowingEnv's interface (batch ``[1]``).

    Args:
        map_name: a map both the simulator and :func:`~torchrl_upms.envs.maps.load_map` know
            (``"udem1"``, ``"loop_empty"``).
        camera_size: ``(H, W)`` of ``"pixels"``, resized from the simulator's 120x160 with
            ``torch.nn.functional.interpolate`` (area).
        frame_skip: simulator steps per env step.
        yaw_gain: the simulator's ``angle`` command is ``omega * yaw_gain``: its dynamics turn
            only about 0.42 rad/s per unit of ``angle`` (measured), too little for udem1's
            tightest curve (radius 0.18 m) at a useful speed within ``[-1, 1]``.
        seed: the seed of the simulator and of the start-pose generator.
        respawn: ``"start"`` (the paper's protocol) or ``"none"``.
        max_steps: truncate after that many steps.
        **sim_kwargs: passed to ``gym_duckietown.envs.DuckietownEnv``.
    """

    def __init__(
        self,
        map_name: str = "udem1",
        *,
        camera_size: tuple[int, int] = (60, 80),
        frame_skip: int = 1,
        seed: int | None = None,
        respawn: str = "start",
        max_steps: int | None = None,
        yaw_gain: float = YAW_GAIN,
        **sim_kwargs,
    ) -> None:
        apply_numpy_shim()
        self.yaw_gain = float(yaw_gain)
        from gym_duckietown.envs import DuckietownEnv

        sim_kwargs.setdefault("domain_rand", False)
        self.sim = DuckietownEnv(
            map_name=map_name,
            camera_height=SIM_CAMERA[0],
            camera_width=SIM_CAMERA[1],
            frame_skip=frame_skip,
            seed=seed if seed is not None else 0,
            max_steps=10**9,
            **sim_kwargs,
        )
        self._frame = np.zeros((*SIM_CAMERA, 3), dtype=np.uint8)
        super().__init__(
            map_name,
            num_envs=1,
            obs="camera",
            camera_size=camera_size,
            frame_rate=self.sim.frame_rate / frame_skip,
            seed=seed,
            respawn=respawn,
            max_steps=max_steps,
            texture_resolution=10.0,
        )

    # ------------------------------------------------------------ the simulator
    def _place(self, idx: torch.Tensor, poses: torch.Tensor) -> None:
        x, z, angle = (float(v) for v in poses[0])
        ts = self.map.tile_size
        i, j = math.floor(x / ts), math.floor(z / ts)
        self.sim.user_tile_start = (i, j)
        self.sim.start_pose = [[x - i * ts, 0.0, z - j * ts], angle]
        self._frame = self.sim.reset()

    def _read_pose(self) -> None:
        self._pos = torch.tensor(
            [[self.sim.cur_pos[0], self.sim.cur_pos[2]]], dtype=torch.float32, device=self.device
        )
        self._angle = torch.tensor([self.sim.cur_angle], dtype=torch.float32, device=self.device)

    def _advance(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        command = action[0].cpu().double().numpy() * np.array([1.0, self.yaw_gain])
        frame, reward, done, info = self.sim.step(command)
        self._frame = frame
        self._sim_reward = float(reward)
        self._read_pose()
        invalid = bool(done) and "invalid" in str(info.get("Simulator", {}).get("msg", ""))
        speed = torch.tensor([float(self.sim.speed)], device=self.device)
        return speed, torch.tensor([invalid], device=self.device)

    def _reward(self, speed, lane, out_of_bounds) -> torch.Tensor:
        return torch.tensor([self._sim_reward], dtype=torch.float32, device=self.device)

    def _respawn(self, back: torch.Tensor) -> None:
        if bool(back[0]):
            self._place(torch.tensor([0]), self._start)
            self._read_pose()

    def render_camera(self) -> torch.Tensor:
        """The simulator's camera frame resized to ``camera_size``: uint8 ``[1, 3, H, W]``."""
        img = torch.from_numpy(np.ascontiguousarray(self._frame)).permute(2, 0, 1)
        img = img.unsqueeze(0).float().to(self.device)
        img = F.interpolate(img, size=self.camera_size, mode="area")
        return img.round().clamp(0, 255).to(torch.uint8)

    def close(self, *args, **kwargs) -> None:
        self.sim.close()
        super().close(*args, **kwargs)


def make_duckietown_teacher(
    map_name: str = "udem1",
    *,
    speed: float = SIM_TEACHER_SPEED,
    yaw_gain: float = YAW_GAIN,
    **kwargs,
) -> PurePursuitTeacher:
    """The pure-pursuit teacher with the simulator's measured speed and yaw scales.

    At ``v = 0.3`` (0.2 m/s) it drove udem1 for 512 steps from 5 random start poses with no
    out-of-bounds (a third of a lap: the simulator's robot is slower than the paper's 512-step
    lap implies); at ``v = 0.5`` it left the road from 3 of them.
    """
    return PurePursuitTeacher(
        map_name,
        speed=speed,
        max_speed=SIM_SPEED_PER_V,
        max_yaw_rate=SIM_YAW_PER_ANGLE * yaw_gain,
        **kwargs,
    )


def make_duckietown_env(
    map_name: str = "udem1",
    *,
    camera_size: tuple[int, int] = (60, 80),
    frame_skip: int = 1,
    seed: int | None = None,
    respawn: str = "start",
    num_envs: int = 1,
    **sim_kwargs,
):
    """A :class:`DuckietownSimEnv`, or ``num_envs`` of them in a ``SerialEnv``."""

    def make(offset: int = 0) -> DuckietownSimEnv:
        return DuckietownSimEnv(
            map_name,
            camera_size=camera_size,
            frame_skip=frame_skip,
            seed=None if seed is None else seed + offset,
            respawn=respawn,
            **sim_kwargs,
        )

    if num_envs == 1:
        return make()
    from functools import partial

    from torchrl.envs import SerialEnv

    return SerialEnv(num_envs, [partial(make, k) for k in range(num_envs)])
