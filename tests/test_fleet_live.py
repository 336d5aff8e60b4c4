"""A fleet's live slots (torchrl_upms.fleet.live): a person's requests of the allocation, the
errors of bad ones, and a person in a fleet run through the trainer (scripted input)."""

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"  # before pygame starts (the keyboard test)

import pytest
import torch

from torchrl_upms import InteractiveTrainer, keys
from torchrl_upms.envs import PurePursuitTeacher, make_env
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.fleet import FleetTeacher, fleet_step, with_fleet_state
from torchrl_upms.fleet.live import LiveSlots, top_of_queue
from torchrl_upms.human.fleet_person import FleetPerson
from torchrl_upms.human.input import InputState, ScriptedInput
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.modules.models import make_state_learner

INF = float("inf")


def state(n):
    return torch.full((n,), -1), torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.long)


def run(live, priorities, steps=1, min_time=5, teacher=None, attended=None, reset_left=None):
    """``steps`` allocation steps from a free fleet (or the state given); the last step."""
    n = len(priorities)
    t, a, r = state(n)
    t = t if teacher is None else teacher
    a = a if attended is None else attended
    r = r if reset_left is None else reset_left
    for _ in range(steps):
        step = live.step(torch.tensor(priorities), t, a, r, min_time=min_time)
        t, a, r = step.teacher, step.attended, step.reset_left
    return step


class TestRequests:
    @pytest.mark.parametrize("robot", [0, 3])
    def test_a_request_sends_the_slot_there(self, robot):
        live = LiveSlots([1], num_teachers=2, num_robots=4)
        live.request(1, robot)
        step = run(live, [0.1, 0.9, 0.5, 0.2])
        assert int(step.teacher[robot]) == 1
        assert int((step.teacher == 1).sum()) == 1
        assert int(step.teacher[1 if robot != 1 else 2]) == 0  # the script: the top one left

    def test_the_top_of_the_queue_is_the_best_unattended_robot(self):
        live = LiveSlots([0], num_teachers=2, num_robots=4)
        teacher = torch.tensor([-1, 1, -1, -1])  # the script is on robot 1, the top one
        live.request(0)
        attended = torch.tensor([0, 9, 0, 0])
        step = run(live, [0.2, 0.9, 0.7, -INF], teacher=teacher, attended=attended)
        assert step.teacher.tolist() == [-1, 1, 0, -1]

    def test_top_of_queue_walks_on_when_none_wants_a_teacher(self):
        free = torch.tensor([True, False, True, True])
        assert top_of_queue(torch.full((4,), -INF), free) == 0
        assert top_of_queue(torch.full((4,), -INF), free & (torch.arange(4) != 0)) == 2
        assert top_of_queue(torch.zeros(4), torch.zeros(4, dtype=torch.bool)) is None

    @pytest.mark.parametrize("min_time", [0, 5, 100])
    def test_a_script_leaves_the_robot_a_person_asks_for(self, min_time):
        live = LiveSlots([0], num_teachers=2, num_robots=3)
        teacher, attended = torch.tensor([1, -1, -1]), torch.tensor([1, 0, 0])  # t_T not met
        live.request(0, 0)
        step = run(live, [0.9, 0.5, 0.1], min_time=min_time, teacher=teacher, attended=attended)
        assert step.teacher.tolist() == [0, 1, -1]
        assert step.attended.tolist() == [1, 1, 0]  # both started anew

    def test_release_frees_at_once_and_the_slot_stays_free(self):
        live = LiveSlots([0], num_teachers=2, num_robots=3)
        live.request(0, 2)
        step = run(live, [0.9, 0.5, 0.1])
        assert step.teacher.tolist() == [1, -1, 0]
        live.release(0)
        step = live.step(
            torch.tensor([0.1, 0.2, 0.9]), step.teacher, step.attended, step.reset_left, min_time=0
        )
        assert step.teacher.tolist() == [-1, -1, 1]  # the script took robot 2 on that step
        for _ in range(5):  # and the allocation never gives the person a robot
            step = live.step(
                torch.rand(3), step.teacher, step.attended, step.reset_left, min_time=0
            )
            assert not bool((step.teacher == 0).any())

    def test_a_robot_another_person_attends_is_not_taken(self):
        live = LiveSlots([0, 1], num_teachers=3, num_robots=3)
        live.request(0, 1)
        step = run(live, [0.1, 0.2, 0.3])
        live.request(1, 1)
        step = live.step(torch.rand(3), step.teacher, step.attended, step.reset_left, min_time=0)
        assert int(step.teacher[1]) == 0 and not bool((step.teacher == 1).any())

    @pytest.mark.parametrize("seed", [0, 1, 2])
    def test_without_live_slots_it_is_the_fleet_step(self, seed):
        g = torch.Generator().manual_seed(seed)
        n, m = 7, 3
        live = LiveSlots([], num_teachers=m, num_robots=n)
        t, a, r = state(n)
        for _ in range(20):
            p = torch.rand(n, generator=g)
            p[torch.rand(n, generator=g) < 0.3] = -INF
            r = torch.where(torch.rand(n, generator=g) < 0.1, 3, r)
            want = fleet_step(p, t, a, r, num_teachers=m, min_time=2)
            got = live.step(p, t, a, r, min_time=2)
            for name in ("teacher", "attended", "reset_left", "idle", "reset_done"):
                assert torch.equal(getattr(got, name), getattr(want, name)), name
            t, a, r = got.teacher, got.attended, got.reset_left


class TestReset:
    def test_requests_of_one_step_apply_in_order(self):
        live = LiveSlots([0], num_teachers=1, num_robots=3)
        t, a, _ = state(3)
        live.request(0, 2)
        live.reset(0)  # on robot 2, which waits: its reset starts on this step
        step = live.step(torch.zeros(3), t, a, torch.tensor([0, 0, 1]), min_time=0)
        assert step.teacher.tolist() == [-1, -1, 0] and bool(step.reset_done[2])

    @pytest.mark.parametrize("t_r", [1, 3])
    def test_a_person_s_robot_resets_only_after_the_request(self, t_r):
        live = LiveSlots([0], num_teachers=1, num_robots=2)
        live.request(0, 0)
        t, a, _ = state(2)
        r = torch.tensor([t_r, 0])  # robot 0 waits for its reset
        step = live.step(torch.zeros(2), t, a, r, min_time=0)
        for _ in range(4):  # attended but not reset: it owes every step still
            step = live.step(
                torch.zeros(2), step.teacher, step.attended, step.reset_left, min_time=0
            )
            assert step.reset_left.tolist() == [t_r, 0] and bool(step.idle[0])
        live.reset(0)
        done = []
        for _ in range(t_r):
            step = live.step(
                torch.zeros(2), step.teacher, step.attended, step.reset_left, min_time=0
            )
            done.append(bool(step.reset_done[0]))
        assert done == [False] * (t_r - 1) + [True] and int(step.reset_left[0]) == 0
        assert not live.resetting  # over: a later violation needs a new request

    def test_reset_of_a_robot_waiting_for_none_does_nothing(self):
        live = LiveSlots([0], num_teachers=1, num_robots=2)
        live.request(0, 1)
        step = run(live, [0.0, 0.0])
        live.reset(0)
        step = live.step(torch.zeros(2), step.teacher, step.attended, step.reset_left, min_time=0)
        assert not live.resetting and not bool(step.idle.any())

    def test_a_script_resets_a_robot_the_person_released(self):
        live = LiveSlots([0], num_teachers=2, num_robots=2)
        live.request(0, 0)
        t, a, _ = state(2)
        step = live.step(torch.tensor([0.0, -INF]), t, a, torch.tensor([2, 0]), min_time=0)
        live.release(0)
        left = []
        for _ in range(2):
            step = live.step(
                torch.tensor([INF, -INF]), step.teacher, step.attended, step.reset_left, min_time=0
            )
            left.append(int(step.reset_left[0]))
        assert left == [1, 0] and int(step.teacher[0]) == 1


class TestBadRequests:
    @pytest.mark.parametrize(
        "call, match",
        [
            (lambda f: f.request(1, 0), "slot=1 is not a live slot of the fleet .live slots: .0.."),
            (lambda f: f.release(1), "slot=1 is not a live slot"),
            (lambda f: f.reset(5), "slot=5 is not a live slot"),
            (lambda f: f.request(0, 4), "robot=4 is out of range: the fleet has 4 robots"),
        ],
    )
    def test_named(self, call, match):
        fleet = FleetTeacher(
            PurePursuitTeacher("loop_empty"), num_robots=4, num_teachers=2, live_slots=[0]
        )
        with pytest.raises(ValueError, match=match):
            call(fleet)

    @pytest.mark.parametrize(
        "slots, match", [([2], r"live_slots\[0\] = 2 is not a teacher"), ([0, 0], "repeats")]
    )
    def test_bad_live_slots(self, slots, match):
        with pytest.raises(ValueError, match=match):
            FleetTeacher(
                PurePursuitTeacher("loop_empty"), num_robots=4, num_teachers=2, live_slots=slots
            )

    def test_a_fleet_without_live_slots_refuses_requests(self):
        fleet = FleetTeacher(PurePursuitTeacher("loop_empty"), num_robots=2, num_teachers=1)
        with pytest.raises(ValueError, match=r"live slots: none"):
            fleet.request(0)

    def test_an_unknown_request_is_named(self):
        with pytest.raises(ValueError, match="'jump'"):
            InputState(requests=("jump",))


H = 12


def person_run(tmp_path, states):
    env = make_env("lane", "loop_empty", num_envs=4, obs="state", seed=0)
    script = PurePursuitTeacher("loop_empty")
    person = FleetPerson(ScriptedInput(states, when_done="neutral"), CommandMapping.lane())
    fleet = FleetTeacher(
        [person, script],
        num_robots=4,
        priority="random",
        live_slots=[0],
        min_time=2,
        reset_time=2,
        action_spec=env.action_spec_unbatched,
    )
    person.attach(fleet, 0)
    env = with_fleet_state(env, fleet)
    torch.manual_seed(0)
    trainer = InteractiveTrainer(
        env,
        fleet,
        make_state_learner(STATE_DIM),
        "hg-dagger",
        episodes=2,
        horizon=H,
        epochs=1,
        checkpoint_dir=str(tmp_path / "run"),
        log_dir=str(tmp_path / "logs"),
    )
    return trainer.train(), person


class TestPersonInAFleetRun:
    def test_only_held_steps_of_the_person_s_robot_are_their_labels(self, tmp_path):
        from torchrl_upms.data.record import load_record

        # Poll 0 is the collector's first call; episode 1's steps are polls H+1 .. 2H.
        states = [InputState() for _ in range(1 + 2 * H)]
        states[H + 2] = InputState(requests=("next",))
        for i in range(H + 4, H + 9):  # 5 held steps with a command
            states[i] = InputState((-1.0, 0.0), takeover=True)
        states[H + 10] = InputState(requests=("release",))
        rows, person = person_run(tmp_path, states)
        assert person.requests == ["next", "release"]
        assert int(rows[1]["interventions"]) == 5
        steps = load_record(tmp_path / "run").steps()
        ep1 = steps[steps.get(("record", "episode")).reshape(-1) == 1]
        mine = ep1.get(keys.FLEET_TEACHER).reshape(-1) == 0
        env = ep1.get(("record", "env")).reshape(-1)
        assert len(set(env[mine].tolist())) == 1  # one robot, for 8 steps (request to release)
        assert int(mine.sum()) == 8
        labelled = ep1.get(("record", "aggregated")).reshape(-1)
        assert bool(labelled[mine].sum() == 5)
        assert torch.equal(labelled & mine, labelled & (ep1.get(keys.MIX_SOURCE).reshape(-1) == 0))
        # Episode 0 (the teacher-only one): the person held nothing, so none of their rows is a
        # label, though the script's are.
        ep0 = steps[steps.get(("record", "episode")).reshape(-1) == 0]
        assert int(ep0.get(("record", "aggregated")).sum()) == int(rows[0]["interventions"]) > 0


class TestFleetFlags:
    def parse(self, *flags):
        from torchrl_upms.cli.recipes.lane import parse_args

        return parse_args(["--obs", "state", *flags])

    @pytest.mark.parametrize(
        "flags, num_envs", [((), 1), (("--num-envs", "3"), 3), (("--fleet-robots", "6"), 6)]
    )
    def test_num_envs_follows_the_fleet(self, flags, num_envs):
        args = self.parse(*flags)
        assert args.num_envs == num_envs

    @pytest.mark.parametrize(
        "priority, params, expected",
        [
            ("cur", None, {"order": "CU"}),
            ("cur", "order=CUR", {"order": "CUR"}),
            ("random", None, {}),
            ("thrifty", None, {"alpha_weight": 0.0}),
        ],
    )
    def test_the_priority_s_parameters(self, priority, params, expected):
        extra = ("--fleet-priority-params", params) if params else ()
        args = self.parse("--fleet-robots", "4", "--fleet-priority", priority, *extra)
        assert args.fleet_params == expected

    @pytest.mark.parametrize(
        "flags, message",
        [
            (("--fleet-robots", "8", "--num-envs", "4"), "--num-envs must be 8 (or left out)"),
            (("--fleet-robots", "2", "--fleet-teachers", "3"), "must be <= --fleet-robots (N = 2)"),
            (
                (
                    "--fleet-teachers",
                    "2",
                ),
                "--fleet-teachers is read with --fleet-robots only",
            ),
            (
                (
                    "--fleet-robots",
                    "0",
                ),
                "--fleet-robots: must be >= 1, got 0",
            ),
            (("--fleet-robots", "4", "--fleet-reset-time", "-1"), "reset-time: must be >= 0"),
            (("--fleet-robots", "4", "--fleet-priority-params", "order"), "is not NAME=VALUE"),
            (("--fleet-robots", "4", "--fleet-priority-params", "order=XY"), "order must be a"),
            (("--teacher", "human", "--num-envs", "2"), "or teach a fleet: --fleet-robots N"),
        ],
    )
    def test_bad_flags_exit_2_naming_them(self, flags, message, capsys):
        with pytest.raises(SystemExit) as exit:
            self.parse(*flags)
        assert exit.value.code == 2
        assert message in capsys.readouterr().err
