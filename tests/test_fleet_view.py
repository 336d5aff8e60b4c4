"""The fleet view, drawn headless (SDL's dummy driver): robots in their state's colour where
the map has them, the person's ring, the attended robot's camera; the fleet keys and their
recording."""

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"  # before pygame starts: a surface and an event queue

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_upms import keys
from torchrl_upms.envs.lane.env import LaneFollowingEnv
from torchrl_upms.envs.lane.keys import ROBOT_POSE
from torchrl_upms.human.fleet_draw import (
    PERSON,
    ROBOT_RADIUS,
    STATE_COLOURS,
    STATE_IDLE,
    STATE_LEARNER,
    STATE_TEACHER,
    queue_of,
    robot_states,
)
from torchrl_upms.human.fleet_view import MAP, SIDE, FleetView
from torchrl_upms.human.input import InputRecorder, InputState, ScriptedInput
from torchrl_upms.human.keyboard import KeyboardInput
from torchrl_upms.human.pygame_window import import_pygame

BLANK = np.full((200, 300, 3), 40, np.uint8)  # a 3 m x 2 m map at 100 px/m


def step_td(poses, source, idle, teacher, priority, pixels=None):
    n = len(poses)
    col = lambda v, dtype: torch.tensor(v, dtype=dtype).reshape(n, 1)  # noqa: E731
    td = TensorDict(
        {
            "pose": torch.tensor(poses, dtype=torch.float32),
            keys.MIX_SOURCE: col(source, torch.long),
            keys.FLEET_IDLE: col(idle, torch.bool),
            keys.FLEET_TEACHER: col(teacher, torch.long),
            keys.FLEET_PRIORITY: col(priority, torch.float32),
            keys.FLEET_RESET_LEFT: col([0] * n, torch.long),
        },
        [n],
    )
    if pixels is not None:
        td.set(keys.PIXELS, pixels)
    return td


def colour_at(view, xy):
    return tuple(view.screen.get_at(xy))[:3]


@pytest.fixture(scope="module")
def view():
    return FleetView(pose_key="pose", frame_fn=lambda: BLANK, pixels_per_metre=100.0)


class TestRobotsOnTheMap:
    POSES = [[0.5, 0.5], [1.5, 1.0], [2.5, 1.5]]

    @pytest.mark.parametrize(
        "source, idle, state",
        [
            (keys.SOURCE_TEACHER, False, STATE_TEACHER),
            (keys.SOURCE_LEARNER, False, STATE_LEARNER),
            (keys.SOURCE_TEACHER, True, STATE_IDLE),  # idle wins over who acted (a no-op)
        ],
    )
    def test_each_robot_in_its_state_colour_at_its_position(self, view, source, idle, state):
        td = step_td(self.POSES, [source, 1, 1], [idle, False, False], [-1, -1, -1], [0, 0, 0])
        view.draw(td)
        assert colour_at(view, view.map_position(0.5, 0.5)) == STATE_COLOURS[state]
        assert colour_at(view, view.map_position(1.5, 1.0)) == STATE_COLOURS[STATE_LEARNER]
        assert colour_at(view, view.map_position(2.2, 0.3)) == (40, 40, 40)  # the map, no robot

    def test_the_map_is_fitted_to_its_panel(self, view):
        view.draw(step_td(self.POSES, [1] * 3, [False] * 3, [-1] * 3, [0] * 3))
        scale, left, top = view._map
        assert scale == pytest.approx(MAP[0] / 300)
        assert view.map_position(0.0, 0.0) == (left, top)
        far = view.map_position(3.0, 2.0)
        assert far[0] == left + MAP[0] and abs(far[1] - (top + 200 * scale)) <= 1

    @pytest.mark.parametrize("person", [0, 2])
    def test_the_person_s_robot_has_the_yellow_ring(self, view, person):
        teacher = [-1, 1, -1]
        teacher[person] = 0  # the view's live slot is teacher 0
        view.draw(step_td(self.POSES, [1] * 3, [False] * 3, teacher, [0.1, 0.2, 0.3]))
        for robot, (x, z) in enumerate(self.POSES):
            cx, cy = view.map_position(x, z)
            ring = colour_at(view, (cx, cy + ROBOT_RADIUS + 5))
            assert (ring == PERSON) == (robot == person), robot

    def test_the_person_s_camera_is_shown(self, view):
        pixels = torch.zeros(3, 60, 80, 3, dtype=torch.uint8)
        for robot, colour in enumerate([(200, 0, 0), (0, 200, 0), (0, 0, 200)]):
            pixels[robot] = torch.tensor(colour, dtype=torch.uint8)
        td = step_td(self.POSES, [1] * 3, [False] * 3, [1, -1, 0], [0] * 3, pixels)
        view.draw(td)
        assert colour_at(view, (MAP[0] + SIDE[0] // 2, SIDE[1] // 2)) == (0, 0, 200)

    def test_on_a_lane_env_s_map(self):
        env = LaneFollowingEnv("loop_empty", num_envs=2, obs="state", seed=0)  # far apart
        td = env.reset()
        view = FleetView(pose_key=ROBOT_POSE, frame_fn=lambda: env.render(60.0))
        n = 2
        td.update(step_td([[0, 0]] * n, [0, 1], [False, True], [0, -1], [0] * n).exclude("pose"))
        view.draw(td)
        pose = td.get(ROBOT_POSE)
        states = robot_states(td).tolist()
        assert states == [STATE_TEACHER, STATE_IDLE]
        for robot in range(n):
            xy = view.map_position(*pose[robot, :2].tolist())
            assert colour_at(view, xy) == STATE_COLOURS[states[robot]]


class TestQueue:
    def test_unattended_robots_that_want_a_teacher_highest_first(self):
        td = step_td(
            [[0, 0]] * 5,
            [1] * 5,
            [False] * 5,
            [-1, 0, -1, -1, -1],
            [0.5, 0.9, float("-inf"), 0.75, 0.25],
        )
        assert queue_of(td, 10) == [(3, 0.75), (0, 0.5), (4, 0.25)]
        assert queue_of(td, 1) == [(3, 0.75)]


class TestFleetKeys:
    @pytest.mark.parametrize(
        "key, name", [("tab", "next"), ("backspace", "release"), ("r", "reset")]
    )
    def test_a_key_press_is_one_request(self, key, name):
        pygame = import_pygame()
        keyboard = KeyboardInput()
        code = pygame.key.key_code(key)
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=code))
        assert keyboard.poll().requests == (name,)
        assert keyboard.poll().requests == ()  # held: no second request
        pygame.event.post(pygame.event.Event(pygame.KEYUP, key=code))
        assert keyboard.poll().requests == ()

    def test_requests_are_recorded_and_replayed(self, tmp_path):
        states = [InputState(), InputState(requests=("next", "reset"))]
        path = tmp_path / "inputs.jsonl"
        recorder = InputRecorder(ScriptedInput(states), path)
        [recorder.poll() for _ in states]
        recorder.close()
        lines = [json.loads(line) for line in path.read_text().splitlines()]
        assert "requests" not in lines[0]  # a recording of one robot stays as it was
        assert lines[1]["requests"] == ["next", "reset"]
        replay = ScriptedInput.from_file(path)
        assert [replay.poll().requests for _ in states] == [(), ("next", "reset")]
