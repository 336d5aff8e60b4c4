"""Every nested key torchrl_upms reads or writes, defined once.

All tensors are float32 ``[*batch, 1]`` unless said otherwise. Import the constants from
here instead of writing key literals anywhere else.

Examples:
    >>> from torchrl_upms import keys
    >>> keys.TEACHER_UNCERTAINTY
    ('teacher', 'uncertainty')
"""

from __future__ import annotations

from tensordict import NestedKey

# Environment side.
OBSERVATION: NestedKey = "observation"
PIXELS: NestedKey = "pixels"
ACTION: NestedKey = "action"
LANE_POSE: NestedKey = ("lane", "pose")  # [dist, angle, dot_dir]
LANE_ROUTE: NestedKey = ("lane", "route")  # [s (m along the route), offset, heading error]
LANE_PROGRESS: NestedKey = ("lane", "progress")  # metres driven along the route this episode
# CarRacing's privileged keys (torchrl_upms.envs.car_racing).
TRACK_AHEAD: NestedKey = ("track", "ahead")  # [K, 2] centre-line points ahead, car frame
TRACK_PROGRESS: NestedKey = ("track", "progress")  # [1] share of the lap's tiles visited
CAR_SPEED: NestedKey = ("car", "speed")  # [1] units/s
ROBOT_POSE: NestedKey = ("robot", "pose")  # [x, z, angle] (privileged)
START_POSE: NestedKey = ("robot", "start_pose")  # [x, z, angle]: the episode's start pose
PENALTY: NestedKey = "penalty"  # bool
OUT_OF_BOUNDS: NestedKey = "out_of_bounds"  # bool
REWARD: NestedKey = "reward"
DONE: NestedKey = "done"
TERMINATED: NestedKey = "terminated"
TRUNCATED: NestedKey = "truncated"

# Teacher side.
TEACHER_ACTION: NestedKey = ("teacher", "action")  # zeros where the teacher gave none
TEACHER_UNCERTAINTY: NestedKey = ("teacher", "uncertainty")  # >= 0, inf = not attending
TEACHER_QUERIED: NestedKey = ("teacher", "queried")  # bool: its action was asked for
TEACHER_IN_CONTROL: NestedKey = ("teacher", "in_control")  # bool state: it acted last step

# Learner side.
LEARNER_ACTION: NestedKey = ("learner", "action")  # mean prediction
LEARNER_UNCERTAINTY: NestedKey = ("learner", "uncertainty")  # >= 0
LEARNER_VARIANCE: NestedKey = ("learner", "variance")  # [*batch, action_dim]

# Explorer side (never stored in the rollout, only passed between modules).
EXPLORER_ACTION: NestedKey = ("explorer", "action")

# Mixing policy.
MIX_ALPHA_TEACHER: NestedKey = ("mix", "alpha_teacher")
MIX_ALPHA_LEARNER: NestedKey = ("mix", "alpha_learner")
MIX_P_TEACHER: NestedKey = ("mix", "p_teacher")
MIX_SOURCE: NestedKey = ("mix", "source")  # int64: 0 teacher, 1 learner, 2 explorer
MIX_IMPOSSIBLE: NestedKey = ("mix", "impossible")  # bool

# Rows of the aggregated dataset (besides the observation keys).
LABEL: NestedKey = "label"  # the action to imitate
LABEL_SOURCE: NestedKey = "label_source"  # int64: 0 teacher label, 1 self-label
EPISODE: NestedKey = "episode"  # int64: the episode the row was collected in

# Values of MIX_SOURCE (and of LABEL_SOURCE: 0 and 1).
SOURCE_TEACHER = 0
SOURCE_LEARNER = 1
SOURCE_EXPLORER = 2


def next_key(key: NestedKey) -> tuple[str, ...]:
    """Returns ``key`` under ``"next"``.

    Examples:
        >>> next_key(("teacher", "in_control"))
        ('next', 'teacher', 'in_control')
    """
    return ("next",) + ((key,) if isinstance(key, str) else tuple(key))
