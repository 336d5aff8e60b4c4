"""The built-in lane-following env: a batched, pure-torch Duckietown-like world, its camera,
its top-down view, its scripted teacher and its maps (:mod:`torchrl_upms.envs.lane.maps`).

Examples:
    >>> from torchrl_upms.envs.lane import LaneFollowingEnv
    >>> LaneFollowingEnv(num_envs=2, obs="state", seed=0).batch_size
    torch.Size([2])
"""

from torchrl_upms.envs.lane.env import LaneFollowingEnv
from torchrl_upms.envs.lane.signals import LaneEvalMetrics, LaneSignals
from torchrl_upms.envs.lane.teacher import (
    LANE_EXPLORERS,
    AuthorsLaneExplorer,
    PurePursuitTeacher,
)

__all__ = [
    "LANE_EXPLORERS",
    "AuthorsLaneExplorer",
    "LaneEvalMetrics",
    "LaneFollowingEnv",
    "LaneSignals",
    "PurePursuitTeacher",
]
