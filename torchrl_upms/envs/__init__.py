"""The envs and their teachers: the built-in lane-following env, the real Duckietown simulator
(the ``duckietown`` extra, imported on demand), Pendulum, CarRacing and LunarLander
(``box2d``), CartPole, and ``StepFlags`` for a gymnasium env's safety and success keys.

Examples:
    >>> from torchrl_upms.envs import ENV_KINDS, LaneFollowingEnv
    >>> ENV_KINDS, LaneFollowingEnv(num_envs=2, obs="state", seed=0).batch_size
    (('lane', 'duckietown'), torch.Size([2]))
"""

from torchrl_upms.envs.cart_pole import make_cart_pole_env, make_cart_pole_teacher
from torchrl_upms.envs.lane.env import LaneFollowingEnv
from torchrl_upms.envs.lane.maps.tile_map import TileMap, load_map
from torchrl_upms.envs.lane.signals import LaneEvalMetrics, LaneSignals
from torchrl_upms.envs.lane.teacher import LANE_EXPLORERS, AuthorsLaneExplorer, PurePursuitTeacher
from torchrl_upms.envs.lunar_lander import make_lunar_lander_env, make_lunar_lander_teacher
from torchrl_upms.envs.make import ENV_KINDS, make_env, make_teacher
from torchrl_upms.envs.step_flags import StepFlags
from torchrl_upms.modules.teachers import with_teacher_state

__all__ = [
    "ENV_KINDS",
    "LANE_EXPLORERS",
    "AuthorsLaneExplorer",
    "LaneEvalMetrics",
    "LaneFollowingEnv",
    "LaneSignals",
    "PurePursuitTeacher",
    "StepFlags",
    "TileMap",
    "load_map",
    "make_cart_pole_env",
    "make_cart_pole_teacher",
    "make_env",
    "make_lunar_lander_env",
    "make_lunar_lander_teacher",
    "make_teacher",
    "with_teacher_state",
]
