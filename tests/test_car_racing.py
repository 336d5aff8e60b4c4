"""CarRacing-v3 with privileged track keys, and its pure-pursuit teacher (the box2d extra)."""

import pytest
import torch

pytest.importorskip("Box2D", reason="Box2D (the box2d extra) is not installed in this venv")
pytestmark = [pytest.mark.box2d, pytest.mark.timeout(600)]

from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_upms import keys  # noqa: E402
from torchrl_upms.envs import car_racing  # noqa: E402
from torchrl_upms.envs.car_racing import (  # noqa: E402
    POINTS_AHEAD,
    TRACK_HALF_WIDTH,
    make_car_racing_env,
    make_car_racing_teacher,
)
from torchrl_upms.envs.lane import keys as lane_keys  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = make_car_racing_env((64, 64))
    yield env
    env.close()


def drive(env, actor, seed: int, steps: int):
    """Runs ``actor`` (td -> action) from ``env.set_seed(seed)``; returns the last step and
    the summed out-of-bounds events."""
    env.set_seed(seed)
    td = env.reset()
    events = 0
    for _ in range(steps):
        td["action"] = actor(td)
        td = env.step(td)
        step = td["next"]
        events += int(step[keys.OUT_OF_BOUNDS].sum())
        if step["done"].any():
            break
        td = step
    return step, events


class TestCarRacingEnv:
    def test_specs_and_keys(self, env):
        check_env_specs(env)
        td = env.reset()
        assert td[keys.PIXELS].shape == (64, 64, 3) and td[keys.PIXELS].dtype == torch.uint8
        assert td[car_racing.TRACK_AHEAD].shape == (POINTS_AHEAD, 2)
        for key in (car_racing.CAR_SPEED, car_racing.TRACK_PROGRESS, keys.OUT_OF_BOUNDS):
            assert td[key].shape == (1,)
        assert td[lane_keys.LANE_POSE].shape == (3,)
        assert keys.TEACHER_IN_CONTROL in td.keys(True, True)

    def test_native_size_is_not_resized(self):
        env = make_car_racing_env((96, 96))
        try:
            assert env.reset()[keys.PIXELS].shape == (96, 96, 3)
        finally:
            env.close()

    def test_track_ahead_is_in_front_at_the_start(self, env):
        env.set_seed(0)
        td = env.reset()
        ahead = td[car_racing.TRACK_AHEAD]
        assert (ahead[:, 0] > 0).all()  # the car starts on the line, facing along it
        assert td[lane_keys.LANE_POSE][0].abs() < 1.0

    def test_leaving_the_road_is_one_event(self, env):
        # Full right lock and gas: the car leaves the road once and stays off a while.
        step, events = drive(env, lambda td: torch.tensor([1.0, 0.5, 0.0]), seed=1, steps=150)
        assert events == 1
        assert step[lane_keys.LANE_POSE][0].abs() > TRACK_HALF_WIDTH


class TestCarRacingTeacher:
    def test_completes_a_lap_on_the_road(self, env):
        teacher = make_car_racing_teacher(always=True, sticky=False)
        step, events = drive(env, lambda td: teacher(td)[keys.TEACHER_ACTION], seed=0, steps=1000)
        assert bool(step["terminated"]) and float(step[car_racing.TRACK_PROGRESS]) > 0.95
        assert events == 0

    def test_gate(self, env):
        td = env.reset()
        teacher = make_car_racing_teacher(sticky=False)
        assert teacher.uncertainty_step(td)[keys.TEACHER_UNCERTAINTY].item() == 0.0  # at rest
        td[car_racing.CAR_SPEED] = torch.tensor([30.0])
        td[lane_keys.LANE_POSE] = torch.tensor([0.5, 0.1, 1.0])
        assert teacher.uncertainty_step(td)[keys.TEACHER_UNCERTAINTY].item() == float("inf")
        td[lane_keys.LANE_POSE] = torch.tensor([3.0, 0.1, 1.0])
        assert teacher.uncertainty_step(td)[keys.TEACHER_UNCERTAINTY].item() == 0.0
        td[lane_keys.LANE_POSE] = torch.tensor([0.0, -0.5, 1.0])
        assert teacher.uncertainty_step(td)[keys.TEACHER_UNCERTAINTY].item() == 0.0
