"""The real Duckietown simulator as a TorchRL env with LaneFollowingEnv's keys.

``DuckietownSimEnv`` composes ``gym_duckietown``'s ``DuckietownEnv`` (dynamics, camera,
reward; one simulator per env, stack several with ``SerialEnv``/``ParallelEnv``) with the
lane signals LaneFollowingEnv uses. Everything measured on the pose -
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
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Unbounded
from torchrl.envs import EnvBase

from torchrl_upms import keys
from torchrl_upms.checks import check_choice, check_int, check_positive
from torchrl_upms.envs.duckietown_compat import apply_numpy_shim
from torchrl_upms.envs.lane.env import RESPAWN_MODES, check_camera_size, done_spec
from torchrl_upms.envs.lane.maps.tile_map import load_map
from torchrl_upms.envs.lane.robot import checked_action
from torchrl_upms.envs.lane.signals import LaneSignals
from torchrl_upms.envs.lane.start_poses import StartPoses, StartPosesMixin, reset_rows
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
from torchrl_upms.envs.lane.topdown import render_topdown

SIM_CAMERA = (120, 160)  # the simulator renders at this size; the learner sees camera_size
YAW_GAIN = 4.0  # omega = 1 asks the simulator for angle 4 (its dynamics turn ~0.42 rad/s per unit)
# Measured on the simulator (udem1, straight drive, steady state after 20 steps at 30 frames/s):
SIM_SPEED_PER_V = 0.683  # m/s per unit of v (v = 0.3 -> 0.205 m/s; v = 0.5 -> 0.341 m/s)
SIM_YAW_PER_ANGLE = 0.42  # rad/s per unit of the simulator's angle command at v = 0.3
# Steps of a learner-alone evaluation that covers udem1's outer loop (10.69 m) once at the
# teacher's speed on the simulator (measured: 0.94-1.03 laps for trained learners); the
# built-in env's faster robot covers about 3 laps in as many steps.
EVAL_LAP_STEPS = 1536
SIM_TEACHER_SPEED = 0.3  # v of the pure-pursuit teacher: 0 out-of-bounds from 5 starts (v = 0.5: 3)


class DuckietownSimEnv(StartPosesMixin, EnvBase):
    """One Duckietown simulator behind LaneFollowingEnv's keys (batch ``[1]``).

    The simulator moves the robot and renders the camera; :class:`LaneSignals` (shared with
    :class:`~torchrl_upms.envs.lane.env.LaneFollowingEnv`) measures the lane keys on
    the simulator's pose, and :class:`StartPoses` schedules the starts: the env implements
    :class:`~torchrl_upms.contracts.StartPoseEnv`.

    Args:
        map_name: a map both the simulator and
            :func:`~torchrl_upms.envs.lane.maps.tile_map.load_map` know (``"udem1"``,
            ``"loop_empty"``).
        camera_size: ``(H, W)`` of ``"pixels"`` (uint8 ``[1, H, W, 3]``), resized from the
            simulator's 120x160 with ``torch.nn.functional.interpolate`` (area).
        frame_skip: simulator steps per env step.
        yaw_gain: the simulator's ``angle`` command is ``omega * yaw_gain``: its dynamics turn
            only about 0.42 rad/s per unit of ``angle`` (measured), too little for udem1's
            tightest curve (radius 0.18 m) at a useful speed within ``[-1, 1]``.
        seed: the seed of the simulator and of the start-pose generator.
        respawn: ``"start"`` (the paper's protocol) or ``"none"``.
        **sim_kwargs: passed to ``gym_duckietown.envs.DuckietownEnv``.
    """

    batch_locked = True

    def __init__(
        self,
        map_name: str = "udem1",
        *,
        camera_size: tuple[int, int] = (60, 80),
        frame_skip: int = 1,
        seed: int | None = None,
        respawn: str = "start",
        yaw_gain: float = YAW_GAIN,
        **sim_kwargs,
    ) -> None:
        check_choice("respawn", respawn, RESPAWN_MODES)  # all before the simulator starts
        camera_size = check_camera_size(camera_size)
        check_int("frame_skip", frame_skip, low=1)
        check_int("seed", seed, optional=True)
        check_positive("yaw_gain", yaw_gain)
        apply_numpy_shim()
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
        super().__init__(device="cpu", batch_size=torch.Size([1]))
        self.frame_rate = float(self.sim.frame_rate) / frame_skip  # env steps per second
        self.camera_size = check_camera_size(camera_size)
        self.yaw_gain, self.respawn = float(yaw_gain), respawn
        self.map = load_map(map_name)
        self.signals = LaneSignals(self.map)
        self.starts = StartPoses(self.signals, 1, self.device, seed)
        self._frame = np.zeros((*SIM_CAMERA, 3), dtype=np.uint8)
        self._start, self._progress, self._s = torch.zeros(1, 3), torch.zeros(1), torch.zeros(1)
        obs = self.signals.observation_spec((1,), self.device)
        obs[keys.PIXELS] = Bounded(0, 255, (1, *self.camera_size, 3), dtype=torch.uint8)
        self.observation_spec = obs
        self.action_spec = Bounded(-1.0, 1.0, shape=(1, 2))
        self.reward_spec = Unbounded(shape=(1, 1))
        self.done_spec = done_spec((1,), self.device)

    # --------------------------------------------------------- the simulator
    def _place(self, pose: torch.Tensor) -> None:
        """Resets the simulator with the robot at ``pose`` ``[3]`` (world frame)."""
        x, z, angle = (float(v) for v in pose)
        ts = self.map.tile_size
        i, j = math.floor(x / ts), math.floor(z / ts)
        self.sim.user_tile_start = (i, j)
        self.sim.start_pose = [[x - i * ts, 0.0, z - j * ts], angle]
        self._frame = self.sim.reset()

    def _pose(self) -> tuple[torch.Tensor, torch.Tensor]:
        pos = torch.tensor([[self.sim.cur_pos[0], self.sim.cur_pos[2]]], dtype=torch.float32)
        return pos, torch.tensor([self.sim.cur_angle], dtype=torch.float32)

    def _observe(self, m) -> TensorDictBase:
        out = TensorDict(self.signals.observe(m, self._start, self._progress), batch_size=[1])
        return out.set(keys.PIXELS, self.render_camera())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        idx, explicit = reset_rows(tensordict, 1, self.device)
        if len(idx):
            self._start = self.starts.for_reset(idx, explicit).reshape(1, 3)
            self._place(self._start[0])
            self._progress = torch.zeros(1)
            self._s = self.map.route_projection(self._start[:, :2])["s"]
        out = self._observe(self.signals.measure(*self._pose()))
        for key in (keys.PENALTY, keys.OUT_OF_BOUNDS, keys.DONE, keys.TERMINATED, keys.TRUNCATED):
            out.set(key, torch.zeros(1, 1, dtype=torch.bool))
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = checked_action(tensordict.get(keys.ACTION))
        command = action[0].double().numpy() * np.array([1.0, self.yaw_gain])
        self._frame, reward, done, info = self.sim.step(command)
        invalid = bool(done) and "invalid" in str(info.get("Simulator", {}).get("msg", ""))
        out_of_bounds = torch.tensor([invalid])
        m = self.signals.measure(*self._pose())
        penalty = self.signals.penalty(m)
        ds = self.signals.progress(self._s, m.route["s"])
        self._progress = self._progress + torch.where(out_of_bounds, 0.0, ds)
        self._s = m.route["s"]
        terminated = out_of_bounds
        if self.respawn == "start":
            terminated = torch.zeros_like(out_of_bounds)
            if invalid:
                self._place(self._start[0])
                m = self.signals.measure(*self._pose())  # observed at the restored pose
                self._s = m.route["s"]
        out = self._observe(m)
        out.set(keys.REWARD, torch.tensor([[float(reward)]]))
        out.set(keys.PENALTY, penalty.unsqueeze(-1))
        out.set(keys.OUT_OF_BOUNDS, out_of_bounds.unsqueeze(-1))
        for key in (keys.TERMINATED, keys.DONE):
            out.set(key, terminated.unsqueeze(-1))
        return out.set(keys.TRUNCATED, torch.zeros(1, 1, dtype=torch.bool))

    def render_camera(self) -> torch.Tensor:
        """The simulator's camera frame resized to ``camera_size``: uint8 ``[1, H, W, 3]``."""
        img = torch.from_numpy(np.ascontiguousarray(self._frame)).permute(2, 0, 1)
        img = F.interpolate(img.unsqueeze(0).float(), size=self.camera_size, mode="area")
        return img.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous()

    def render(self, pixels_per_metre: float = 100.0) -> torch.Tensor:
        """A top-down RGB uint8 frame ``[H, W, 3]`` of the map and the robot."""
        pos, angle = self._pose()
        return render_topdown(self.map, pos, angle, pixels_per_metre)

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
    check_int("num_envs", num_envs, low=1)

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
