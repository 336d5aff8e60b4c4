"""StartPoses: where each robot of a lane env starts: explicit, scheduled, or drawn.

A lane env composes one to implement :class:`~torchrl_upms.contracts.StartPoseEnv`: a
collector schedules the same poses for every algorithm, a reset tensordict may carry explicit
ones under ``("robot", "start_pose")``, and otherwise they are drawn from the env's own seeded
generator.

Examples:
    >>> import torch
    >>> from torchrl_upms.envs.lane.signals import LaneSignals
    >>> from torchrl_upms.envs.lane.maps.tile_map import load_map
    >>> starts = StartPoses(LaneSignals(load_map("loop_empty")), num_envs=2, seed=0)
    >>> starts.for_reset(torch.tensor([0, 1]), explicit=None).shape
    torch.Size([2, 3])
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms.envs.lane.keys import START_POSE
from torchrl_upms.envs.lane.signals import LaneSignals


def reset_rows(
    tensordict: TensorDictBase | None, num_envs: int, device
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The env indices a reset touches (TorchRL's ``"_reset"`` mask; all without one) and the
    explicit start poses ``[num_envs, 3]`` it carries, if any."""
    mask = torch.ones(num_envs, dtype=torch.bool, device=device)
    explicit = None
    if tensordict is not None:
        reset = tensordict.get("_reset", None)
        if reset is not None:
            mask = reset.reshape(num_envs).bool()
        explicit = tensordict.get(START_POSE, None)
    return mask.nonzero().flatten(), explicit


class StartPoses:
    """The start poses of ``num_envs`` robots.

    Args:
        signals: the lane signals of the map (draws and checks poses).
        num_envs: the robots.
        device: where poses live.
        seed: the seed of the generator (``None``: a random one).
    """

    def __init__(
        self, signals: LaneSignals, num_envs: int, device=None, seed: int | None = None
    ) -> None:
        self.signals, self.num_envs, self.device = signals, num_envs, device
        self.rng = torch.Generator(device=device or "cpu")
        self.scheduled: torch.Tensor | None = None
        self.seed(seed)

    def seed(self, seed: int | None) -> None:
        """Seeds the generator (``None``: from torch's global generator)."""
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.rng.manual_seed(int(seed))

    def sample(self, num: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``num`` valid start poses ``[num, 3]``, drawn with ``generator`` (own if None)."""
        gen = self.rng if generator is None else generator
        return self.signals.sample_start_poses(num, gen, device=self.device)

    def schedule(self, poses: torch.Tensor | None) -> None:
        """Every later reset of env ``i`` starts at ``poses[i]`` (``None``: draw)."""
        if poses is not None:
            poses = torch.as_tensor(poses, dtype=torch.float32, device=self.device)
            if poses.shape != (self.num_envs, 3):
                raise ValueError(
                    f"start poses must have shape [num_envs, 3] = [{self.num_envs}, 3], got "
                    f"{list(poses.shape)}."
                )
            self.signals.check_poses(poses, "set_start_poses()")
        self.scheduled = poses

    def for_reset(self, idx: torch.Tensor, explicit: torch.Tensor | None) -> torch.Tensor:
        """The start poses ``[len(idx), 3]`` of the robots ``idx``: explicit (checked), else
        scheduled, else drawn."""
        if explicit is not None:
            poses = explicit.reshape(self.num_envs, 3).to(self.device, torch.float32)[idx]
            self.signals.check_poses(poses, f"{START_POSE!r} (envs {idx.tolist()})")
            return poses
        if self.scheduled is not None:
            return self.scheduled[idx]
        return self.sample(len(idx))


class StartPosesMixin:
    """:class:`~torchrl_upms.contracts.StartPoseEnv` for an env holding a :class:`StartPoses`
    as ``self.starts`` (the lane envs): the four methods delegate to it, and TorchRL's
    ``set_seed`` seeds it."""

    starts: StartPoses

    def sample_start_poses(self, num: int, generator: torch.Generator | None = None):
        """``num`` start poses ``[num, 3]`` on the right lane (``generator``: own if None)."""
        return self.starts.sample(num, generator)

    def set_start_poses(self, poses: torch.Tensor | None) -> None:
        """Schedules the start poses ``[num_envs, 3]`` of every later reset (``None``: draw)."""
        self.starts.schedule(poses)

    def rng_state(self) -> torch.Tensor:
        """The state of the env's generator (start poses, randomisation)."""
        return self.starts.rng.get_state()

    def set_rng_state(self, state: torch.Tensor) -> None:
        """Restores :meth:`rng_state`."""
        self.starts.rng.set_state(state)

    def _set_seed(self, seed: int | None) -> None:
        self.starts.seed(seed)
