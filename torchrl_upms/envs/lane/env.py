"""LaneFollowingEnv: batched, pure-torch, Duckietown-like lane following with a camera.

The env composes small parts: the robot's differential drive (:mod:`~torchrl_upms.envs.lane.robot`),
the ground camera (:mod:`~torchrl_upms.envs.lane.camera`), the lane signals shared with the real
simulator (:mod:`~torchrl_upms.envs.lane.signals`) and the top-down view
(:mod:`~torchrl_upms.envs.lane.topdown`). The teacher drives at ``v = 0.52`` (0.63 m/s): one lap of
udem1's outer loop (10.69 m) in 512 steps at 30 frames/s.

``obs="camera"`` renders an egocentric RGB uint8 image ``[*B, H, W, 3]`` (TorchRL's layout)
under ``"pixels"``; ``obs="state"`` gives a float vector under ``"observation"``. Every step
writes the lane keys (:mod:`~torchrl_upms.envs.lane.keys`), ``"penalty"`` and
``"out_of_bounds"`` (the simulator's pose check fails: centre, a wheel or the front off the
drivable tiles). With ``respawn="start"`` an out-of-bounds robot is put back at its episode's
start pose and the episode goes on (the paper's protocol); with ``respawn="none"`` it
terminates. The reward is Duckietown's ``speed * dot_dir - 10 |dist|``, and -1000 when out of
bounds. For a time limit append TorchRL's ``StepCounter(max_steps)``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_upms import keys
from torchrl_upms._utils.compiled import CompiledOrEager
from torchrl_upms.checks import (
    check_bool,
    check_choice,
    check_int,
    check_length,
    check_positive,
    check_real,
)
from torchrl_upms.envs.lane.camera import TEXTURE_RESOLUTION, GroundCamera, check_camera_size
from torchrl_upms.envs.lane.maps.tile_map import TileMap, load_map
from torchrl_upms.envs.lane.robot import MAX_SPEED, MAX_YAW_RATE, checked_action, differential_drive
from torchrl_upms.envs.lane.signals import STATE_DIM, LaneSignals
from torchrl_upms.envs.lane.start_poses import StartPoses, StartPosesMixin, reset_rows
from torchrl_upms.envs.lane.topdown import render_topdown

OBS_MODES = ("camera", "state")
RESPAWN_MODES = ("start", "none")


def check_start_noise(start_noise) -> None:
    """``(offset m, heading rad)``: two finite numbers >= 0, or an error naming the value."""
    check_length("start_noise (offset, heading)", start_noise, 2)
    for i, value in enumerate(start_noise):
        check_real(f"start_noise[{i}]", value, low=0)


def done_spec(batch: tuple[int, ...], device) -> Composite:
    """``done``, ``terminated`` and ``truncated`` bool ``[*B, 1]``."""
    flag = Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=device)
    return Composite(
        done=flag.clone(),
        terminated=flag.clone(),
        truncated=flag.clone(),
        shape=batch,
        device=device,
    )


class LaneFollowingEnv(StartPosesMixin, EnvBase):
    """Batched Duckietown-like lane following, rendered and simulated in torch.

    Args:
        map_name: a built-in map (``"udem1"``, ``"loop_empty"``), a map YAML path or a
            :class:`~torchrl_upms.envs.lane.maps.tile_map.TileMap`.
        num_envs: the batch size (independent robots on the same map).
        obs: ``"camera"`` (``"pixels"``) or ``"state"`` (``"observation"``).
        camera_size: ``(H, W)`` of the camera image.
        frame_rate: steps per second (the integration step is ``1 / frame_rate``).
        device: where everything lives.
        seed: the seed of the env's generator (start poses, randomisation).
        respawn: ``"start"`` puts an out-of-bounds robot back at its start pose, ``"none"``
            terminates its episode.
        domain_rand: randomise colour gain/bias per env at every reset.
        start_noise: ``(offset m, heading rad)`` half-ranges of the start-pose noise.
        max_speed: m/s at ``v = 1``; max_yaw_rate: rad/s at ``omega = 1``.
        texture_resolution: texture pixels per metre.
        compile_signals: run the step's lane measurements, pose check and state vector
            through ``torch.compile`` (:class:`~torchrl_upms._utils.compiled.CompiledOrEager`: eager
            if it fails): faster steps for seconds of compilation in a fresh process (the
            rates: ``benchmarks/simulator_rate.py``, ``benchmarks/RESULTS.md``). Values equal
            eager up to float rounding, so a seed's counts are not the eager env's.
            (TorchRL's own ``compile=True`` compiles the whole ``step_and_maybe_reset``
            instead, with no fallback; RESULTS.md compares the two.)

    Reset with explicit start poses by passing ``("robot", "start_pose")`` ``[*B, 3]``
    (``x, z, angle``) in the reset tensordict, or schedule them for every later reset with
    :meth:`set_start_poses`; draw reproducible ones with :meth:`sample_start_poses`. The env
    implements :class:`~torchrl_upms.contracts.StartPoseEnv`.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = LaneFollowingEnv("loop_empty", num_envs=4, obs="state", seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(10)
        >>> td["next", "lane", "pose"].shape
        torch.Size([4, 10, 3])
        >>> LaneFollowingEnv(num_envs=2, seed=0).reset()["pixels"].shape
        torch.Size([2, 60, 80, 3])
    """

    batch_locked = True

    def __init__(
        self,
        map_name: str | TileMap = "udem1",
        *,
        num_envs: int = 1,
        obs: str = "camera",
        camera_size: tuple[int, int] = (60, 80),
        frame_rate: float = 30.0,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        respawn: str = "start",
        domain_rand: bool = False,
        start_noise: tuple[float, float] = (0.03, 0.15),
        max_speed: float = MAX_SPEED,
        max_yaw_rate: float = MAX_YAW_RATE,
        texture_resolution: float = TEXTURE_RESOLUTION,
        compile_signals: bool = False,
    ) -> None:
        check_choice("obs", obs, OBS_MODES)
        check_choice("respawn", respawn, RESPAWN_MODES)
        check_int("num_envs", num_envs, low=1)
        check_int("seed", seed, optional=True)
        rates = {"frame_rate": frame_rate, "max_speed": max_speed, "max_yaw_rate": max_yaw_rate}
        for name, value in {**rates, "texture_resolution": texture_resolution}.items():
            check_positive(name, value)  # a max_yaw_rate < 0 would mirror the steering
        check_start_noise(start_noise)
        check_bool("domain_rand", domain_rand)
        check_bool("compile_signals", compile_signals)
        self.camera_size = check_camera_size(camera_size)
        self.map = map_name if isinstance(map_name, TileMap) else load_map(map_name)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.obs_mode, self.respawn = num_envs, obs, respawn
        self.frame_rate = float(frame_rate)
        self.dt = 1.0 / frame_rate
        self.domain_rand = domain_rand
        self.max_speed, self.max_yaw_rate = float(max_speed), float(max_yaw_rate)
        self.signals = LaneSignals(self.map, start_noise)
        n, dev = num_envs, self.device
        self._pos, self._angle = torch.zeros(n, 2, device=dev), torch.zeros(n, device=dev)
        self._start = torch.zeros(n, 3, device=dev)
        self._progress, self._s = torch.zeros(n, device=dev), torch.zeros(n, device=dev)
        self._gain, self._bias = torch.ones(n, 3, 1, device=dev), torch.zeros(n, 3, 1, device=dev)
        self.camera = None
        if obs == "camera":
            self.camera = GroundCamera(
                self.map, self.camera_size, texture_resolution=texture_resolution, device=dev
            )
        self._measure, self._valid_pose = self.signals.measure, self.map.valid_pose
        self._state_vector = self.signals.state_vector
        if compile_signals:  # per env: the map and its methods may be shared with other envs
            self._measure = CompiledOrEager(self._measure, "LaneSignals.measure")
            self._valid_pose = CompiledOrEager(self._valid_pose, "TileMap.valid_pose")
            self._state_vector = CompiledOrEager(self._state_vector, "LaneSignals.state_vector")
            # Not the camera render: compiled, it ran no faster than ATen's grid_sample.
        self.starts = StartPoses(self.signals, n, dev, seed)
        self.rng = self.starts.rng
        self._make_spec()

    def _make_spec(self) -> None:
        b, dev = (self.num_envs,), self.device
        obs = self.signals.observation_spec(b, dev)
        if self.obs_mode == "camera":
            shape = (*b, *self.camera_size, 3)
            obs[keys.PIXELS] = Bounded(0, 255, shape=shape, dtype=torch.uint8, device=dev)
        else:
            obs[keys.OBSERVATION] = Unbounded(shape=(*b, STATE_DIM), device=dev)
        self.observation_spec = obs
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 2), device=dev)
        self.reward_spec = Unbounded(shape=(*b, 1), device=dev)
        self.done_spec = done_spec(b, dev)

    @property
    def compiled(self) -> bool:
        """Whether the lane measurements go through ``torch.compile`` (``compile_signals``)."""
        return isinstance(self._measure, CompiledOrEager)

    # ------------------------------------------------------------ reset, step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.num_envs
        idx, explicit = reset_rows(tensordict, n, self.device)
        if len(idx):
            poses = self.starts.for_reset(idx, explicit)
            self._start[idx] = poses
            self._pos[idx], self._angle[idx] = poses[:, :2], poses[:, 2]
            self._progress[idx] = 0.0
            self._s[idx] = self.map.route_projection(poses[:, :2])["s"]
            if self.domain_rand:
                u = torch.rand(len(idx), 2, 3, 1, generator=self.rng, device=self.device)
                self._gain[idx] = 0.7 + 0.6 * u[:, 0]
                self._bias[idx] = 0.15 * (u[:, 1] - 0.5)
        false = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        out = self._observe(self._measure(self._pos, self._angle))
        for key in (keys.PENALTY, keys.OUT_OF_BOUNDS, keys.DONE, keys.TERMINATED, keys.TRUNCATED):
            out.set(key, false.clone())
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = checked_action(tensordict.get(keys.ACTION).to(self.device))
        scales = {"dt": self.dt, "max_speed": self.max_speed, "max_yaw_rate": self.max_yaw_rate}
        self._pos, self._angle, speed = differential_drive(self._pos, self._angle, action, **scales)
        out_of_bounds = ~self._valid_pose(self._pos, self._angle)
        signals = self.signals
        m = self._measure(self._pos, self._angle)
        reward = signals.reward(speed, m, out_of_bounds)
        penalty = signals.penalty(m)
        ds = signals.progress(self._s, m.route["s"])
        self._progress = self._progress + torch.where(out_of_bounds, 0.0, ds)
        self._s = m.route["s"]
        terminated = out_of_bounds
        if self.respawn == "start":
            terminated = torch.zeros_like(out_of_bounds)
            if bool(out_of_bounds.any()):
                back = out_of_bounds
                self._pos = torch.where(back.unsqueeze(-1), self._start[:, :2], self._pos)
                self._angle = torch.where(back, self._start[:, 2], self._angle)
                m = self._measure(self._pos, self._angle)  # observed at the restored poses
                self._s = m.route["s"]
        out = self._observe(m)
        out.set(keys.REWARD, reward.unsqueeze(-1))
        for key, flag in [(keys.PENALTY, penalty), (keys.OUT_OF_BOUNDS, out_of_bounds)]:
            out.set(key, flag.unsqueeze(-1))
        for key in (keys.TERMINATED, keys.DONE):
            out.set(key, terminated.unsqueeze(-1))
        return out.set(keys.TRUNCATED, torch.zeros_like(terminated).unsqueeze(-1))

    def _observe(self, m) -> TensorDictBase:
        out = TensorDict(
            self.signals.observe(m, self._start, self._progress),
            batch_size=self.batch_size,
            device=self.device,
        )
        if self.camera is not None:
            out.set(keys.PIXELS, self.render_camera())
        else:
            out.set(keys.OBSERVATION, self._state_vector(m))
        return out

    # ----------------------------------------------------------------- render
    def render_camera(self) -> torch.Tensor:
        """The egocentric camera image of every robot, uint8 ``[N, H, W, 3]``."""
        if self.camera is None:
            raise RuntimeError("render_camera() needs obs='camera'.")
        gain, bias = (self._gain, self._bias) if self.domain_rand else (None, None)
        return self.camera.render(self._pos, self._angle, gain, bias)

    def render(self, pixels_per_metre: float = 100.0) -> torch.Tensor:
        """A top-down RGB uint8 frame ``[H, W, 3]``: the map, the route and every robot."""
        return render_topdown(self.map, self._pos, self._angle, pixels_per_metre)
