"""LaneSignals: what a lane-following env measures on a robot's pose, for any dynamics.

Both :class:`~torchrl_upms.envs.lane.env.LaneFollowingEnv` (torch kinematics) and
:class:`~torchrl_upms.envs.duckietown.DuckietownSimEnv` (the real simulator) call it, so the
keys mean the same on both: ``("lane", "pose")`` = ``[dist, angle, dot_dir]`` with the
simulator's conventions (``dist > 0`` right of the lane curve, ``angle > 0`` heading right of
its tangent, against the curve the heading selects), ``("lane", "route")`` =
``[s, offset, heading error]``, ``("lane", "progress")`` (metres driven along the route this
episode), the robot and start poses, and ``"penalty"`` (the robot's centre is left of the road
centre line, i.e. in the opposite lane, or it heads against the route).

Examples:
    >>> import torch
    >>> from torchrl_upms.envs.lane.maps.tile_map import load_map
    >>> signals = LaneSignals(load_map("loop_empty"))
    >>> start = signals.sample_start_poses(2, torch.Generator().manual_seed(0))
    >>> m = signals.measure(start[:, :2], start[:, 2])
    >>> bool(signals.penalty(m).any())
    False
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchrl.data import Binary, Composite, Unbounded

from torchrl_upms import keys
from torchrl_upms.envs.lane.keys import LANE_POSE, LANE_PROGRESS, LANE_ROUTE, ROBOT_POSE, START_POSE
from torchrl_upms.envs.lane.maps.heading import (
    heading_vector,
    right_vector,
    tangent_heading,
    tangent_right,
    wrap_angle,
)
from torchrl_upms.envs.lane.maps.route import RouteProjection
from torchrl_upms.envs.lane.maps.tile_map import LANE_OFFSET, LanePose, TileMap

STATE_DIM = 7
STATE_LOOKAHEAD = (0.15, 0.30)  # m along the route, for the state observation
REWARD_OUT_OF_BOUNDS = -1000.0
START_MARGIN = 1.3  # start poses pass the pose check with the robot scaled by this


@dataclass(frozen=True)
class LaneMeasurement:
    """The route projection, heading error (``[N]``, > 0 left of the route) and lane pose of
    robots at ``pos`` heading ``angle``."""

    pos: torch.Tensor
    angle: torch.Tensor
    route: RouteProjection
    heading_error: torch.Tensor
    lane: LanePose


class LaneSignals:
    """Measures robots on ``tile_map``: lane pose, route, progress, penalty, reward, state.

    Args:
        tile_map: the map.
        start_noise: ``(offset m, heading rad)`` half-ranges of the start-pose noise.
    """

    def __init__(self, tile_map: TileMap, start_noise: tuple[float, float] = (0.03, 0.15)):
        self.map = tile_map
        self.start_noise = start_noise

    # ------------------------------------------------------------------ specs
    def observation_spec(self, batch: tuple[int, ...], device) -> Composite:
        """The specs of every lane key and of ``"penalty"`` / ``"out_of_bounds"``."""
        spec = Composite(shape=batch, device=device)
        for key, dim in [(LANE_POSE, 3), (LANE_ROUTE, 3), (ROBOT_POSE, 3), (START_POSE, 3)]:
            spec[key] = Unbounded(shape=(*batch, dim), device=device)
        spec[LANE_PROGRESS] = Unbounded(shape=(*batch, 1), device=device)
        for key in (keys.PENALTY, keys.OUT_OF_BOUNDS):
            spec[key] = Binary(n=1, shape=(*batch, 1), dtype=torch.bool, device=device)
        return spec

    # ------------------------------------------------------------ start poses
    def sample_start_poses(self, num: int, generator: torch.Generator, device=None):
        """Draws ``num`` start poses ``[num, 3]`` on the right lane, with small noise.

        Uniform along the route, then uniform in ``+-start_noise`` (offset, heading); poses
        that fail the pose check (at the simulator's spawn margin, x1.3) are drawn again.
        """
        out = torch.empty(num, 3, device=device)
        todo = torch.ones(num, dtype=torch.bool, device=device)
        for _ in range(100):  # rejection rounds, each vectorised over the batch
            k = int(todo.sum())
            if k == 0:
                return out
            u = torch.rand(k, 3, generator=generator, device=device)
            point, tangent = self.map.route_point(u[:, 0] * self.map.route_length)
            offset = (2 * u[:, 1] - 1) * self.start_noise[0]
            xz = point + offset.unsqueeze(-1) * tangent_right(tangent)
            angle = tangent_heading(tangent) + (2 * u[:, 2] - 1) * self.start_noise[1]
            poses = torch.cat([xz, angle.unsqueeze(-1)], -1)
            ok = self.map.valid_pose(xz, angle, factor=START_MARGIN)
            idx = todo.nonzero().flatten()
            out[idx[ok]] = poses[ok]
            todo[idx[ok]] = False
        raise RuntimeError("Could not draw valid start poses on this map.")

    def check_poses(self, poses: torch.Tensor, what: str) -> None:
        """Raises a ``ValueError`` naming the rows of ``poses [N, 3]`` that are off the road."""
        bad = ~self.map.valid_pose(poses[:, :2], poses[:, 2])
        if bool(bad.any()):
            raise ValueError(
                f"{what} holds poses off the road at rows {bad.nonzero().flatten().tolist()}: "
                f"{poses[bad].tolist()}."
            )

    # -------------------------------------------------------------- measuring
    def measure(self, pos: torch.Tensor, angle: torch.Tensor) -> LaneMeasurement:
        """Route projection, heading error and lane pose at ``pos [N, 2]``, ``angle [N]``."""
        route = self.map.route_projection(pos)
        heading_error = wrap_angle(angle - tangent_heading(route["tangent"]))
        return LaneMeasurement(pos, angle, route, heading_error, self.map.lane_pose(pos, angle))

    def penalty(self, m: LaneMeasurement) -> torch.Tensor:
        """Bool ``[N]``: in the opposite lane, or heading against the route."""
        wrong_lane = m.route["offset"] < -LANE_OFFSET * self.map.tile_size
        return wrong_lane | (torch.cos(m.heading_error) < 0)

    def progress(self, s_before: torch.Tensor, s_after: torch.Tensor) -> torch.Tensor:
        """Metres ``[N]`` driven along the route between two arc lengths (wrapped at a lap)."""
        length = self.map.route_length
        return torch.remainder(s_after - s_before + length / 2, length) - length / 2

    def reward(self, speed, m: LaneMeasurement, out_of_bounds: torch.Tensor) -> torch.Tensor:
        """Duckietown's ``speed * dot_dir - 10 |dist|``; -1000 out of bounds."""
        reward = speed.abs() * m.lane["dot_dir"] - 10 * m.lane["dist"].abs()
        return torch.where(out_of_bounds, REWARD_OUT_OF_BOUNDS, reward)

    def state_vector(self, m: LaneMeasurement) -> torch.Tensor:
        """The state observation ``[N, 7]``: scaled offset, heading error, points ahead."""
        feats = [m.route["offset"] / 0.1, torch.sin(m.heading_error), torch.cos(m.heading_error)]
        fwd, right = heading_vector(m.angle), right_vector(m.angle)
        for ahead in STATE_LOOKAHEAD:
            point, _ = self.map.route_point(m.route["s"] + ahead)
            d = point - m.pos
            feats += [(d * fwd).sum(-1) / 0.3, (d * right).sum(-1) / 0.3]
        return torch.stack(feats, -1)

    def observe(self, m: LaneMeasurement, start: torch.Tensor, progress: torch.Tensor) -> dict:
        """The lane keys of robots measured as ``m`` (``start [N, 3]``, ``progress [N]``)."""
        lane, route = m.lane, m.route
        return {
            LANE_POSE: torch.stack([lane["dist"], lane["angle_rad"], lane["dot_dir"]], -1),
            LANE_ROUTE: torch.stack([route["s"], route["offset"], m.heading_error], -1),
            ROBOT_POSE: torch.cat([m.pos, m.angle.unsqueeze(-1)], -1),
            START_POSE: start.clone(),
            LANE_PROGRESS: progress.unsqueeze(-1).clone(),
        }


class LaneEvalMetrics:
    """Evaluation extras of the lane envs (an :class:`~torchrl_upms.contracts.EvalMetricsFn`).

    ``eval_laps``: route distance driven over the rollout / lap length (mean per robot);
    ``eval_mean_abs_dist``: the mean ``|dist|`` of ``("lane", "pose")`` (m).

    Args:
        tile_map: the map driven (its route length is one lap).

    Examples:
        >>> from torchrl_upms.envs.lane.env import LaneFollowingEnv
        >>> env = LaneFollowingEnv("loop_empty", num_envs=2, obs="state", seed=0)
        >>> metrics = LaneEvalMetrics(env.map)(env.rollout(5), env)
        >>> sorted(metrics)
        ['eval_laps', 'eval_mean_abs_dist']
    """

    def __init__(self, tile_map: TileMap) -> None:
        self.lap = tile_map.route_length

    def __call__(self, rollout, env) -> dict[str, float | None]:
        step = rollout.get("next")
        dist = step.get(LANE_POSE)[..., 0].abs()  # [*B, T]
        progress = step.get(LANE_PROGRESS)[..., -1, :]
        return {
            "eval_laps": float(progress.mean()) / self.lap,
            "eval_mean_abs_dist": float(dist.mean()),
        }
