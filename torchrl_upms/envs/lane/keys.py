"""The keys of the lane-following envs (LaneFollowingEnv and the real Duckietown simulator).

All float32 ``[*batch, D]``. They are privileged: teachers and metrics read them, learners
see only ``"pixels"`` or ``"observation"``. CarRacing writes ``LANE_POSE`` with the same
meaning (signed distance to the centre line, heading error, its cosine).

Examples:
    >>> LANE_POSE
    ('lane', 'pose')
"""

from __future__ import annotations

from tensordict import NestedKey

LANE_POSE: NestedKey = ("lane", "pose")  # [dist, angle, dot_dir] (the simulator's lane pose)
LANE_ROUTE: NestedKey = ("lane", "route")  # [s (m along the route), offset, heading error]
LANE_PROGRESS: NestedKey = ("lane", "progress")  # [1] metres driven along the route
ROBOT_POSE: NestedKey = ("robot", "pose")  # [x, z, angle]
START_POSE: NestedKey = ("robot", "start_pose")  # [x, z, angle]: the episode's start pose
