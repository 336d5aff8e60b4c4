"""LaneFollowingEnv: batched, pure-torch, Duckietown-like lane following with a camera.

Kinematics. An action is ``(v, omega)`` in ``[-1, 1]`` (DuckietownEnv's convention). The
robot is a differential drive: the command asks for a forward speed ``v * max_speed`` (m/s,
1.2 by default, the simulator's robot speed) and a yaw rate ``omega * max_yaw_rate`` (rad/s,
``2 pi`` by default; positive turns left); each wheel's speed ``v_fwd -+ yaw * 0.102 / 2`` is
clipped to ``+-max_speed``, and the pose is integrated at the midpoint heading over
``1 / frame_rate`` s. The teacher drives at ``v = 0.52`` (0.63 m/s): one lap of udem1's outer
loop (10.69 m) in 512 steps at 30 frames/s.

Camera. ``obs="camera"`` renders an egocentric RGB uint8 image ``[*B, 3, H, W]`` (channels
first) under ``"pixels"``: each pixel's ray from a camera 0.108 m above the ground, 0.066 m ahead
of the rotation centre, tilted 19.15 deg down with a 75 deg vertical field of view (the
Duckietown camera) meets the ground at a fixed point in the robot frame; one ``grid_sample``
of the map texture at those points, moved by every robot's pose, renders the whole batch.
Above the horizon is sky. ``obs="state"`` gives a float vector under ``"observation"``.

Safety signals. Every step writes ``("lane", "pose")`` = ``[dist, angle, dot_dir]`` with the
simulator's conventions (``dist > 0`` right of the lane curve, ``angle > 0`` heading right of
its tangent, against the curve the heading selects), ``"penalty"`` (the robot's centre is left
of the road centre line, i.e. in the opposite lane, or it heads against the route), and
``"out_of_bounds"`` (the simulator's pose check fails: centre, a wheel or the front off the
drivable tiles). With ``respawn="start"`` an out-of-bounds robot is put back at its episode's
start pose and the episode goes on (the paper's protocol); with ``respawn="none"`` it
terminates. The reward is Duckietown's ``speed * dot_dir - 10 |dist|``, and -1000 when out of
bounds.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_upms import keys
from torchrl_upms.envs.maps import (
    CAMERA_FORWARD,
    LANE_OFFSET,
    TileMap,
    heading_vector,
    load_map,
    right_vector,
)

OBS_MODES = ("camera", "state")
RESPAWN_MODES = ("start", "none")
MAX_SPEED = 1.2  # m/s at v = 1 (and the wheel speed limit)
MAX_YAW_RATE = 2 * math.pi  # rad/s at omega = 1
WHEEL_DIST = 0.102
CAMERA_HEIGHT = 0.108
CAMERA_TILT_DEG = 19.15
CAMERA_FOV_Y_DEG = 75.0
MAX_VIEW_DIST = 6.0  # m: farther ground points render as haze
REWARD_OUT_OF_BOUNDS = -1000.0
SKY = (0.62, 0.72, 0.85)
STATE_DIM = 7
STATE_LOOKAHEAD = (0.15, 0.30)  # m along the route, for the state observation


def camera_ground_points(
    height: int, width: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where each camera pixel's ray meets the ground, in the robot frame.

    Returns:
        ``(forward, right, ground)``: ``[H * W]`` metres ahead of the rotation centre and to the
        right, and a bool mask of the pixels that see the ground (the rest see the sky).
    """
    f = (height / 2) / math.tan(math.radians(CAMERA_FOV_Y_DEG) / 2)
    v, u = torch.meshgrid(
        torch.arange(height, dtype=torch.float64) + 0.5,
        torch.arange(width, dtype=torch.float64) + 0.5,
        indexing="ij",
    )
    x_c, y_c = (u - width / 2) / f, (v - height / 2) / f  # right, down; forward = 1
    tilt = math.radians(CAMERA_TILT_DEG)
    ray_f = math.cos(tilt) - y_c * math.sin(tilt)
    ray_up = -math.sin(tilt) - y_c * math.cos(tilt)
    lam = CAMERA_HEIGHT / (-ray_up).clamp_min(1e-9)
    forward = CAMERA_FORWARD + lam * ray_f
    right = lam * x_c
    ground = (ray_up < 0) & (torch.hypot(forward, right) < MAX_VIEW_DIST)
    return forward.flatten().float(), right.flatten().float(), ground.flatten()


class LaneFollowingEnv(EnvBase):
    """Batched Duckietown-like lane following, rendered and simulated in torch.

    Args:
        map_name: a built-in map (``"udem1"``, ``"loop_empty"``) or a map YAML path.
        num_envs: the batch size (independent robots on the same map).
        obs: ``"camera"`` (``"pixels"``) or ``"state"`` (``"observation"``).
        camera_size: ``(H, W)`` of the camera image.
        frame_rate: steps per second (the integration step is ``1 / frame_rate``).
        device: where everything lives.
        seed: the seed of the env's generator (start poses, randomisation).
        respawn: ``"start"`` puts an out-of-bounds robot back at its start pose, ``"none"``
            terminates its episode.
        max_steps: truncate episodes after that many steps (``None``: never).
        domain_rand: randomise colour gain/bias per env at every reset.
        start_noise: ``(offset m, heading rad)`` half-ranges of the start-pose noise.
        max_speed: m/s at ``v = 1``; max_yaw_rate: rad/s at ``omega = 1``.
        texture_resolution: texture pixels per metre.

    Reset with explicit start poses by passing ``("robot", "start_pose")`` ``[*B, 3]``
    (``x, z, angle``) in the reset tensordict; draw reproducible ones with
    :meth:`sample_start_poses`.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = LaneFollowingEnv("loop_empty", num_envs=4, obs="state", seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(10)
        >>> td["next", "lane", "pose"].shape
        torch.Size([4, 10, 3])
        >>> LaneFollowingEnv(num_envs=2, seed=0).reset()["pixels"].shape
        torch.Size([2, 3, 60, 80])
    """

    batch_locked = True

    def __init__(
        self,
        map_name: str = "udem1",
        *,
        num_envs: int = 1,
        obs: str = "camera",
        camera_size: tuple[int, int] = (60, 80),
        frame_rate: float = 30.0,
        device: str | torch.device = "cpu",
        seed: int | None = None,
        respawn: str = "start",
        max_steps: int | None = None,
        domain_rand: bool = False,
        start_noise: tuple[float, float] = (0.03, 0.15),
        max_speed: float = MAX_SPEED,
        max_yaw_rate: float = MAX_YAW_RATE,
        texture_resolution: float = 200.0,
    ) -> None:
        if obs not in OBS_MODES:
            raise ValueError(f"obs={obs!r} is not one of {OBS_MODES}.")
        if respawn not in RESPAWN_MODES:
            raise ValueError(f"respawn={respawn!r} is not one of {RESPAWN_MODES}.")
        if (
            not isinstance(camera_size, (tuple, list))
            or len(camera_size) != 2
            or not all(isinstance(s, int) and s >= 8 for s in camera_size)
        ):
            raise ValueError(
                f"camera_size={camera_size!r} must be a pair of ints (H, W), each >= 8."
            )
        if num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} must be >= 1.")
        self.map = map_name if isinstance(map_name, TileMap) else load_map(map_name)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs = num_envs
        self.obs_mode = obs
        self.camera_size = tuple(camera_size)
        self.dt = 1.0 / frame_rate
        self.respawn = respawn
        self.max_steps = max_steps
        self.domain_rand = domain_rand
        self.start_noise = start_noise
        self.max_speed = float(max_speed)
        self.max_yaw_rate = float(max_yaw_rate)
        dev = self.device
        n = num_envs
        self._pos = torch.zeros(n, 2, device=dev)
        self._angle = torch.zeros(n, device=dev)
        self._start = torch.zeros(n, 3, device=dev)
        self._steps = torch.zeros(n, dtype=torch.long, device=dev)
        self._progress = torch.zeros(n, device=dev)
        self._s = torch.zeros(n, device=dev)
        self._gain = torch.ones(n, 3, 1, device=dev)
        self._bias = torch.zeros(n, 3, 1, device=dev)
        if obs == "camera":
            self._texture = self.map.texture(texture_resolution).to(dev).unsqueeze(0)
            fwd, right, ground = camera_ground_points(*self.camera_size)
            self._cam_forward, self._cam_right = fwd.to(dev), right.to(dev)
            self._cam_ground = ground.to(dev)
            self._sky = torch.tensor(SKY, device=dev).view(1, 3, 1)
        self._scheduled: torch.Tensor | None = None
        self._make_spec()
        self.rng = torch.Generator(device=dev)
        self._set_seed(seed)

    # ----------------------------------------------------------------- specs
    def _make_spec(self) -> None:
        n = self.num_envs
        b = (n,)
        obs = Composite(shape=b, device=self.device)
        if self.obs_mode == "camera":
            h, w = self.camera_size
            obs["pixels"] = Bounded(
                0, 255, shape=(*b, 3, h, w), dtype=torch.uint8, device=self.device
            )
        else:
            obs[keys.OBSERVATION] = Unbounded(shape=(*b, STATE_DIM), device=self.device)
        for key, dim in [
            (keys.LANE_POSE, 3),
            (keys.LANE_ROUTE, 3),
            (keys.ROBOT_POSE, 3),
            (keys.START_POSE, 3),
            (keys.LANE_PROGRESS, 1),
        ]:
            obs[key] = Unbounded(shape=(*b, dim), device=self.device)
        obs[keys.PENALTY] = Binary(n=1, shape=(*b, 1), dtype=torch.bool, device=self.device)
        obs[keys.OUT_OF_BOUNDS] = Binary(n=1, shape=(*b, 1), dtype=torch.bool, device=self.device)
        self.observation_spec = obs
        self.action_spec = Bounded(-1.0, 1.0, shape=(*b, 2), device=self.device)
        self.reward_spec = Unbounded(shape=(*b, 1), device=self.device)
        flag = Binary(n=1, shape=(*b, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag.clone(),
            terminated=flag.clone(),
            truncated=flag.clone(),
            shape=b,
            device=self.device,
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.rng.manual_seed(int(seed))

    # ------------------------------------------------------------ start poses
    def sample_start_poses(self, num: int, generator: torch.Generator | None = None):
        """Draws ``num`` start poses ``[num, 3]`` on the right lane, with small noise.

        Uniform along the route, then uniform in ``+-start_noise`` (offset, heading); poses
        that fail the pose check (at the simulator's spawn margin, x1.3) are drawn again.
        """
        gen = self.rng if generator is None else generator
        dev = self.device
        out = torch.empty(num, 3, device=dev)
        todo = torch.ones(num, dtype=torch.bool, device=dev)
        for _ in range(100):
            k = int(todo.sum())
            if k == 0:
                return out
            u = torch.rand(k, 3, generator=gen, device=dev)
            s = u[:, 0] * self.map.route_length
            point, tangent = self.map.route_point(s)
            offset = (2 * u[:, 1] - 1) * self.start_noise[0]
            right = torch.stack([-tangent[:, 1], tangent[:, 0]], -1)
            xz = point + offset.unsqueeze(-1) * right
            heading = torch.atan2(-tangent[:, 1], tangent[:, 0])
            angle = heading + (2 * u[:, 2] - 1) * self.start_noise[1]
            poses = torch.cat([xz, angle.unsqueeze(-1)], -1)
            ok = self.map.valid_pose(xz, angle, factor=1.3)
            idx = todo.nonzero().flatten()
            out[idx[ok]] = poses[ok]
            todo[idx[ok]] = False
        raise RuntimeError("Could not draw valid start poses on this map.")

    def set_start_poses(self, poses: torch.Tensor | None) -> None:
        """Schedules the start poses ``[num_envs, 3]`` of every later reset (``None``: draw).

        A reset without explicit ``("robot", "start_pose")`` then restarts env ``i`` at
        ``poses[i]``; this is how a collector gives every algorithm the same starts.
        """
        if poses is not None:
            poses = torch.as_tensor(poses, dtype=torch.float32, device=self.device)
            if poses.shape != (self.num_envs, 3):
                raise ValueError(
                    f"start poses must have shape [num_envs, 3] = [{self.num_envs}, 3], got "
                    f"{list(poses.shape)}."
                )
            bad = ~self.map.valid_pose(poses[:, :2], poses[:, 2])
            if bool(bad.any()):
                raise ValueError(
                    f"start poses {bad.nonzero().flatten().tolist()} are off the road."
                )
        self._scheduled = poses

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        n = self.num_envs
        mask = torch.ones(n, dtype=torch.bool, device=self.device)
        start = None
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
            if reset is not None:
                mask = reset.reshape(n).bool()
            start = tensordict.get(keys.START_POSE, None)
        idx = mask.nonzero().flatten()
        if len(idx):
            if start is not None:
                poses = start.reshape(n, 3).to(self.device, torch.float32)[idx]
                bad = ~self.map.valid_pose(poses[:, :2], poses[:, 2])
                if bool(bad.any()):
                    raise ValueError(
                        f"{keys.START_POSE!r} holds invalid poses (off the road) for envs "
                        f"{idx[bad].tolist()}: {poses[bad].tolist()}."
                    )
            elif self._scheduled is not None:
                poses = self._scheduled[idx]
            else:
                poses = self.sample_start_poses(len(idx))
            self._start[idx] = poses
            self._pos[idx] = poses[:, :2]
            self._angle[idx] = poses[:, 2]
            self._steps[idx] = 0
            self._progress[idx] = 0.0
            self._place(idx, poses)
            self._s[idx] = self.map.route_projection(poses[:, :2])["s"]
            if self.domain_rand:
                u = torch.rand(len(idx), 2, 3, 1, generator=self.rng, device=self.device)
                self._gain[idx] = 0.7 + 0.6 * u[:, 0]
                self._bias[idx] = 0.15 * (u[:, 1] - 0.5)
        out = self._observe(*self._measure())
        false = torch.zeros(n, 1, dtype=torch.bool, device=self.device)
        out.update(
            {
                keys.PENALTY: false.clone(),
                keys.OUT_OF_BOUNDS: false.clone(),
                "done": false.clone(),
                "terminated": false.clone(),
                "truncated": false.clone(),
            }
        )
        return out

    # ------------------------------------------------------------------- step
    def _advance(self, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Moves every robot one step; returns ``(speed, out_of_bounds)``, ``[N]`` each.

        Differential-drive kinematics here; a subclass may step a simulator instead.
        """
        v_cmd = action[:, 0] * self.max_speed
        w_cmd = action[:, 1] * self.max_yaw_rate
        half = w_cmd * WHEEL_DIST / 2
        left = (v_cmd - half).clamp(-self.max_speed, self.max_speed)
        right = (v_cmd + half).clamp(-self.max_speed, self.max_speed)
        v, w = (left + right) / 2, (right - left) / WHEEL_DIST
        mid = self._angle + w * self.dt / 2
        self._pos = self._pos + (v * self.dt).unsqueeze(-1) * heading_vector(mid)
        self._angle = torch.remainder(self._angle + w * self.dt + math.pi, 2 * math.pi) - math.pi
        return v, ~self.map.valid_pose(self._pos, self._angle)

    def _reward(self, speed: torch.Tensor, lane: dict, out_of_bounds: torch.Tensor):
        """Duckietown's ``speed * dot_dir - 10 |dist|``; -1000 out of bounds."""
        reward = speed.abs() * lane["dot_dir"] - 10 * lane["dist"].abs()
        return torch.where(out_of_bounds, REWARD_OUT_OF_BOUNDS, reward)

    def _place(self, idx: torch.Tensor, poses: torch.Tensor) -> None:
        """Hook: robots ``idx`` start at ``poses`` (a simulator-backed subclass moves them)."""

    def _respawn(self, back: torch.Tensor) -> None:
        """Puts the ``back`` robots at their episode's start pose."""
        self._pos = torch.where(back.unsqueeze(-1), self._start[:, :2], self._pos)
        self._angle = torch.where(back, self._start[:, 2], self._angle)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION).to(self.device).clamp(-1.0, 1.0)
        speed, out_of_bounds = self._advance(action)
        self._steps += 1

        route, heading_err, lane = self._measure()
        reward = self._reward(speed, lane, out_of_bounds)
        penalty = (route["offset"] < -LANE_OFFSET * self.map.tile_size) | (
            torch.cos(heading_err) < 0
        )
        ds = (
            torch.remainder(route["s"] - self._s + self.map.route_length / 2, self.map.route_length)
            - self.map.route_length / 2
        )
        self._progress = self._progress + torch.where(out_of_bounds, 0.0, ds)
        self._s = route["s"]

        measured = (route, heading_err, lane)
        if self.respawn == "start" and bool(out_of_bounds.any()):
            self._respawn(out_of_bounds)
            measured = self._measure()  # the observation is taken at the restored poses
            self._s = measured[0]["s"]
            terminated = torch.zeros_like(out_of_bounds)
        else:
            terminated = out_of_bounds
        truncated = (
            self._steps >= self.max_steps
            if self.max_steps is not None
            else torch.zeros_like(terminated)
        )
        out = self._observe(*measured)
        out.update(
            {
                "reward": reward.unsqueeze(-1),
                keys.PENALTY: penalty.unsqueeze(-1),
                keys.OUT_OF_BOUNDS: out_of_bounds.unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
                "done": (terminated | truncated).unsqueeze(-1),
            }
        )
        return out

    def _heading_error(self, tangent: torch.Tensor) -> torch.Tensor:
        """Robot heading minus route heading, wrapped to ``(-pi, pi]``; > 0 means left of it."""
        route_heading = torch.atan2(-tangent[:, 1], tangent[:, 0])
        return torch.remainder(self._angle - route_heading + math.pi, 2 * math.pi) - math.pi

    # ------------------------------------------------------------ observation
    def _measure(self) -> tuple[dict, torch.Tensor, dict]:
        """Route projection, heading error and lane pose at the current poses."""
        route = self.map.route_projection(self._pos)
        return (
            route,
            self._heading_error(route["tangent"]),
            self.map.lane_pose(self._pos, self._angle),
        )

    def _observe(self, route: dict, heading_err: torch.Tensor, lane: dict) -> TensorDictBase:
        lane_pose = torch.stack([lane["dist"], lane["angle_rad"], lane["dot_dir"]], -1)
        out = TensorDict(
            {
                keys.LANE_POSE: lane_pose,
                keys.LANE_ROUTE: torch.stack([route["s"], route["offset"], heading_err], -1),
                keys.ROBOT_POSE: torch.cat([self._pos, self._angle.unsqueeze(-1)], -1),
                keys.START_POSE: self._start.clone(),
                keys.LANE_PROGRESS: self._progress.unsqueeze(-1).clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )
        if self.obs_mode == "camera":
            out.set("pixels", self.render_camera())
        else:
            out.set(keys.OBSERVATION, self._state_vector(route, heading_err))
        return out

    def _state_vector(self, route: dict, heading_err: torch.Tensor) -> torch.Tensor:
        feats = [route["offset"] / 0.1, torch.sin(heading_err), torch.cos(heading_err)]
        fwd, right = heading_vector(self._angle), right_vector(self._angle)
        for ahead in STATE_LOOKAHEAD:
            point, _ = self.map.route_point(route["s"] + ahead)
            d = point - self._pos
            feats += [(d * fwd).sum(-1) / 0.3, (d * right).sum(-1) / 0.3]
        return torch.stack(feats, -1)

    def render_camera(self) -> torch.Tensor:
        """The egocentric camera image of every robot, uint8 ``[N, 3, H, W]``."""
        h, w = self.camera_size
        n = self.num_envs
        cos, sin = torch.cos(self._angle).unsqueeze(-1), torch.sin(self._angle).unsqueeze(-1)
        f, r = self._cam_forward.unsqueeze(0), self._cam_right.unsqueeze(0)
        x = self._pos[:, :1] + f * cos + r * sin
        z = self._pos[:, 1:] - f * sin + r * cos
        x_max, z_max = self.map.extent
        grid = torch.stack([x * (2 / x_max) - 1, z * (2 / z_max) - 1], -1)  # [N, P, 2]
        grid = grid.reshape(1, n * h, w, 2)
        img = F.grid_sample(
            self._texture, grid, mode="bilinear", padding_mode="border", align_corners=False
        )  # [1, 3, N*H, W]
        img = img.reshape(3, n, h * w).transpose(0, 1)  # [N, 3, P]
        img = torch.where(self._cam_ground.view(1, 1, -1), img, self._sky)
        if self.domain_rand:
            img = img * self._gain + self._bias
        return (img.clamp(0, 1) * 255).round().to(torch.uint8).reshape(n, 3, h, w)

    # ----------------------------------------------------------------- render
    def render(self, pixels_per_metre: float = 100.0) -> torch.Tensor:
        """A top-down RGB uint8 frame ``[H, W, 3]``: the map, the route and every robot."""
        tex = self.map.texture(pixels_per_metre)
        _, h, w = tex.shape
        zs = (torch.arange(h) + 0.5) / pixels_per_metre
        xs = (torch.arange(w) + 0.5) / pixels_per_metre
        z, x = torch.meshgrid(zs, xs, indexing="ij")
        route = self.map.route.points
        near_route = torch.zeros(h, w, dtype=torch.bool)
        ij = (route * pixels_per_metre).long()
        ij[:, 0].clamp_(0, w - 1)
        ij[:, 1].clamp_(0, h - 1)
        near_route[ij[:, 1], ij[:, 0]] = True
        tex[:, near_route] = torch.tensor([0.2, 0.8, 0.9]).unsqueeze(-1)
        pos, angle = self._pos.cpu(), self._angle.cpu()
        colours = torch.tensor(
            [[0.9, 0.2, 0.2], [0.2, 0.4, 0.95], [0.95, 0.6, 0.1], [0.6, 0.2, 0.8]]
        )
        for k in range(len(pos)):
            body = torch.hypot(x - pos[k, 0], z - pos[k, 1]) < 0.06
            nose_xz = pos[k] + 0.07 * heading_vector(angle[k])
            nose = torch.hypot(x - nose_xz[0], z - nose_xz[1]) < 0.025
            tex[:, body] = colours[k % len(colours)].unsqueeze(-1)
            tex[:, nose] = 1.0
        return (tex.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).contiguous()
