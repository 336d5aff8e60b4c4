"""DuckietownSimEnv: the real simulator behind LaneFollowingEnv's keys.

Runs only where the simulator is installed (the ``duckietown`` extra, in its own venv).
"""

import math
import os

import pytest
import torch

pytest.importorskip(
    "gym_duckietown",
    reason="the Duckietown simulator (duckietown extra) is not installed in this venv",
)
pytestmark = [pytest.mark.duckietown, pytest.mark.timeout(600)]
os.environ.pop("DISPLAY", None)  # headless (EGL)

from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_upms import keys  # noqa: E402
from torchrl_upms.envs.duckietown import make_duckietown_env, make_duckietown_teacher  # noqa: E402
from torchrl_upms.envs.lane import keys as lane_keys  # noqa: E402
from torchrl_upms.envs.lane.env import LaneFollowingEnv  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = make_duckietown_env("udem1", seed=0)
    yield env
    env.close()


def test_check_env_specs(env):
    check_env_specs(env)


def test_same_keys_as_lane_following(env):
    ours = LaneFollowingEnv("udem1", num_envs=1, seed=0)
    assert set(env.observation_spec.keys(True, True)) == set(ours.observation_spec.keys(True, True))
    assert env.action_spec.shape == ours.action_spec.shape
    td = env.reset()
    assert td["pixels"].shape == (1, 60, 80, 3) and td["pixels"].dtype == torch.uint8


def test_explicit_start_pose_and_lane_pose_match_the_simulator(env):
    poses = LaneFollowingEnv("udem1", seed=0).sample_start_poses(
        1, torch.Generator().manual_seed(3)
    )
    td = env.reset(TensorDict({lane_keys.START_POSE: poses}, [1]))
    torch.testing.assert_close(td[lane_keys.ROBOT_POSE], poses, atol=1e-5, rtol=0)
    sim = env.sim
    lane = sim.get_lane_pos2(sim.cur_pos, sim.cur_angle)
    dist, angle, dot_dir = td[lane_keys.LANE_POSE][0].tolist()
    assert dist == pytest.approx(lane.dist, abs=1e-5)
    assert angle == pytest.approx(lane.angle_rad, abs=1e-4)
    assert dot_dir == pytest.approx(lane.dot_dir, abs=1e-5)


def test_leaving_the_road_respawns_at_start(env):
    poses = LaneFollowingEnv("udem1", seed=0).sample_start_poses(
        1, torch.Generator().manual_seed(4)
    )
    poses[0, 2] -= math.pi / 2  # face the right edge of the road
    td = env.reset(TensorDict({lane_keys.START_POSE: poses}, [1]))
    for _ in range(200):
        td["action"] = torch.tensor([[1.0, 0.0]])
        td = env.step(td)
        nxt = td["next"]
        assert not nxt["terminated"].any()
        if nxt[keys.OUT_OF_BOUNDS].any():
            torch.testing.assert_close(nxt[lane_keys.ROBOT_POSE], poses, atol=1e-5, rtol=0)
            return
        td = nxt
    pytest.fail("never left the road")


def test_teacher_drives_without_leaving_the_road(env):
    teacher = make_duckietown_teacher(always=True, sticky=False)
    poses = LaneFollowingEnv("udem1", seed=0).sample_start_poses(
        1, torch.Generator().manual_seed(11)
    )
    td = env.reset(TensorDict({lane_keys.START_POSE: poses}, [1]))
    out_of_bounds = 0
    for _ in range(512):
        td["action"] = teacher(td)[keys.TEACHER_ACTION]
        td = env.step(td)["next"]
        out_of_bounds += int(td[keys.OUT_OF_BOUNDS].sum())
    assert out_of_bounds == 0
    assert td[lane_keys.LANE_PROGRESS].item() > 0.3 * env.map.route_length


def test_several_simulators_in_a_serial_env():
    envs = make_duckietown_env("loop_empty", seed=0, num_envs=2)
    try:
        check_env_specs(envs)
        rollout = envs.rollout(5, break_when_any_done=False)
        assert rollout.batch_size == (2, 1, 5)  # 2 simulators of batch [1], 5 steps
        assert rollout["next", "pixels"].shape == (2, 1, 5, 60, 80, 3)
        first = rollout[..., 0][lane_keys.ROBOT_POSE]
        assert not torch.equal(first[0], first[1])  # different seeds, different starts
    finally:
        envs.close()
