"""Fleet teaching as Fleet-DAgger's benchmark runs it (issue 36): the budgeted random, C.U.R.'s
warm-up penalty and a quantile threshold, teleoperated attended robots, the steps a human
acted, and ``benchmarks/fleet_sweep.py``'s priority parameters and budget-matched random."""

import importlib.util
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from torchrl_upms import keys
from torchrl_upms.fleet import FleetPolicy, FleetTally, FleetTeacher, make_priority
from torchrl_upms.fleet.fleet_dagger import CURPriority, RandomPriority
from torchrl_upms.fleet.priority_registry import PriorityContext
from torchrl_upms.mixing import RationalMixPolicy
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher

SWEEP_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "fleet_sweep.py"


def load_sweep():
    spec = importlib.util.spec_from_file_location("fleet_sweep", SWEEP_PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def never_gated():
    """A script whose gate never fires (U_T = inf): the rule never gives it a row itself."""
    return GatedTeacher(
        lambda td: torch.full((*td.batch_size, 2), 0.5),
        lambda td: torch.zeros(*td.batch_size, 1, dtype=torch.bool),
        sticky=False,
    )


def fleet_rows(fleet, n, dim=3):
    return TensorDict(
        {
            "observation": torch.zeros(n, dim),
            ("learner", "uncertainty"): torch.zeros(n, 1),
            ("learner", "action"): torch.zeros(n, 2),
            **fleet.initial_state(n),
        },
        [n],
    )


def run_fleet(fleet, n, steps):
    """``steps`` allocation steps with the carried state fed back; teachers busy per step."""
    td, busy = fleet_rows(fleet, n), []
    for _ in range(steps):
        out = fleet.uncertainty_step(td)
        busy.append(int((out["fleet", "teacher"] >= 0).sum()))
        td = fleet_rows(fleet, n)
        for key in (keys.FLEET_TEACHER, keys.FLEET_ATTENDED, keys.FLEET_RESET_LEFT):
            td.set(key, out.get(key).clone())
    return busy


def context(n, m, u_l=None, blocked=None, teacher_only=False, seed=0):
    return PriorityContext(
        u_teacher=torch.zeros(n),
        u_learner=torch.zeros(n) if u_l is None else u_l,
        blocked=torch.zeros(n, dtype=torch.bool) if blocked is None else blocked,
        num_teachers=m,
        policy=None,
        generator=torch.Generator().manual_seed(seed),
        teacher_only=teacher_only,
    )


class TestBudgetedRandom:
    @pytest.mark.parametrize("mean_busy,std_dev", [(0.0, 0.0), (1.0, 0.1), (2.5, 0.1), (4.0, 0.0)])
    def test_teachers_busy_meet_the_budget(self, mean_busy, std_dev):
        """t_T = 1 (no lock past a step): the busy count is the budget's draw (clipped to
        [0, M], so the edges are exact only without noise)."""
        steps = 400
        params = {"action_budget": mean_busy * steps, "num_steps": steps, "std_dev": std_dev}
        fleet = FleetTeacher(
            never_gated(),
            num_robots=20,
            num_teachers=4,
            priority="random",
            priority_params=params,
            min_time=1,
            seed=0,
        )
        busy = run_fleet(fleet, 20, steps)
        assert sum(busy) / steps == pytest.approx(mean_busy, abs=0.1)
        assert max(busy) <= 4

    def test_without_a_budget_every_teacher_is_busy(self):
        fleet = FleetTeacher(never_gated(), num_robots=20, num_teachers=4, priority="random")
        assert run_fleet(fleet, 20, 30) == [4] * 30

    @pytest.mark.parametrize("min_time", [3, 5])
    def test_a_teacher_stays_its_min_time_on_a_zero_budget(self, min_time):
        fleet = FleetTeacher(
            never_gated(),
            num_robots=6,
            num_teachers=2,
            priority="random",
            priority_params={"action_budget": 0, "num_steps": 10},
            min_time=min_time,
        )
        td = fleet_rows(fleet, 6)
        td.set(keys.FLEET_TEACHER, torch.tensor([[0], [-1], [-1], [-1], [-1], [-1]]))
        td.set(keys.FLEET_ATTENDED, torch.tensor([[1], [0], [0], [0], [0], [0]]))
        kept = []
        for _ in range(min_time + 1):
            out = fleet.uncertainty_step(td)
            kept.append(int(out["fleet", "teacher"][0]))
            td = fleet_rows(fleet, 6)
            for key in (keys.FLEET_TEACHER, keys.FLEET_ATTENDED, keys.FLEET_RESET_LEFT):
                td.set(key, out.get(key).clone())
        assert kept == [0] * (min_time - 1) + [-1, -1]

    def test_the_teacher_only_episode_is_no_part_of_the_budget(self):
        priority = RandomPriority(action_budget=0, num_steps=10)
        attended = torch.zeros(5, 1, dtype=torch.long)
        td = TensorDict({keys.FLEET_TEACHER: attended - 1, keys.FLEET_ATTENDED: attended}, [5])
        assert bool(torch.isfinite(priority(td, context(5, 2, teacher_only=True))).all())
        assert not bool(torch.isfinite(priority(td, context(5, 2))).any())

    @pytest.mark.parametrize(
        "kwargs,match",
        [
            ({"action_budget": 10}, "num_steps"),
            ({"num_steps": 10}, "action_budget"),
            ({"action_budget": -1, "num_steps": 10}, "action_budget"),
            ({"action_budget": 1, "num_steps": 0}, "num_steps"),
            ({"std_dev": -0.1}, "std_dev"),
            ({"constraints": "yes"}, "constraints"),
        ],
    )
    def test_bad_input_is_named(self, kwargs, match):
        with pytest.raises((ValueError, TypeError), match=match):
            make_priority("random", **kwargs)


class TestCURAsThePaperRanIt:
    def test_the_warm_up_penalty_sends_no_teacher_to_a_violator(self):
        priority = CURPriority(order="CU", uncertainty_thresh=0.05, warmup_penalty=3)
        blocked = torch.tensor([True, False, False])
        u = torch.tensor([0.0, 0.5, 0.0])
        td = TensorDict({}, [3])
        wanted = []
        priority(td, context(3, 1, u_l=u, blocked=blocked, teacher_only=True))  # not counted
        for _ in range(5):
            out = priority(td, context(3, 1, u_l=u, blocked=blocked))
            wanted.append(torch.isfinite(out).tolist())
        assert wanted[:3] == [[False, True, False]] * 3  # warm-up: the violator is penalised
        assert wanted[3:] == [[True, True, False]] * 2
        assert int(priority.steps) == 5

    @pytest.mark.parametrize("quantile", [0.5, 0.9])
    def test_a_quantile_of_the_learners_own_u(self, quantile):
        """Robots above that quantile of U_L want a teacher, whatever U_L's scale."""
        g = torch.Generator().manual_seed(0)
        priority = CURPriority(order="U", uncertainty_quantile=quantile, window=50)
        td, wants = TensorDict({}, [100]), []
        for _ in range(50):
            u = 1e-4 * torch.rand(100, generator=g)  # far below any fixed threshold
            wanted = torch.isfinite(priority(td, context(100, 10, u_l=u)))
            wants.append(float(wanted.float().mean()))
        assert sum(wants[10:]) / 40 == pytest.approx(1 - quantile, abs=0.05)

    def test_the_quantile_window_round_trips_a_state_dict(self):
        priority = CURPriority(order="U", uncertainty_quantile=0.5)
        priority(TensorDict({}, [4]), context(4, 1, u_l=torch.arange(4.0)))
        clone = CURPriority(order="U", uncertainty_quantile=0.5)
        clone.load_state_dict(priority.state_dict())
        torch.testing.assert_close(clone.history, priority.history, equal_nan=True)
        assert int(clone.steps) == 1

    @pytest.mark.parametrize(
        "kwargs,match",
        [
            ({"warmup_penalty": -1}, "warmup_penalty"),
            ({"warmup_penalty": 1.5}, "warmup_penalty"),
            ({"uncertainty_quantile": 1.0}, "uncertainty_quantile"),
            ({"uncertainty_quantile": 0.0}, "uncertainty_quantile"),
            ({"window": 0}, "window"),
            ({"free_teachers": "false"}, "free_teachers"),
            ({"order": 5}, "order"),
        ],
    )
    def test_bad_input_is_named(self, kwargs, match):
        with pytest.raises((ValueError, TypeError), match=match):
            make_priority("cur", **kwargs)


class TestTeleoperatedFleet:
    def make(self, teleoperate):
        torch.manual_seed(0)
        fleet = FleetTeacher(
            never_gated(), num_robots=6, num_teachers=2, priority="random", teleoperate=teleoperate
        )
        return fleet, FleetPolicy(RationalMixPolicy(fleet, make_state_learner(3)))

    @pytest.mark.parametrize("teleoperate", [False, True])
    def test_an_attended_robot_is_driven_by_its_teacher(self, teleoperate):
        fleet, policy = self.make(teleoperate)
        out = policy(TensorDict({"observation": torch.zeros(6, 3), **fleet.initial_state(6)}, [6]))
        attended = (out["fleet", "teacher"] >= 0).reshape(-1)
        teacher = (out["mix", "source"] == keys.SOURCE_TEACHER).reshape(-1)
        assert int(attended.sum()) == 2
        assert torch.equal(teacher, attended if teleoperate else torch.zeros_like(attended))
        assert torch.equal(out["teacher", "queried"].reshape(-1), teacher)
        driven = out["action"][teacher]
        torch.testing.assert_close(driven, torch.full_like(driven, 0.5))

    def test_bad_input_is_named(self):
        with pytest.raises(TypeError, match="teleoperate"):
            FleetTeacher(never_gated(), num_robots=2, num_teachers=1, teleoperate="yes")
        fleet = FleetTeacher(never_gated(), num_robots=2, num_teachers=1)
        with pytest.raises(TypeError, match="teleoperate"):
            FleetPolicy(RationalMixPolicy(fleet, make_state_learner(3)), teleoperate=1)


class TestActedSteps:
    @pytest.mark.parametrize(
        "source,idle,acted",
        [
            ([0, 0, 1, 1], [False] * 4, 2),
            ([1, 1, 1, 1], [False] * 4, 0),
            ([1, 1, 1, 1], [True, False, False, False], 1),
        ],
    )
    def test_only_steps_a_human_drove_or_reset_count(self, source, idle, acted):
        tally = FleetTally(num_teachers=2, num_robots=2)
        tally.add(
            TensorDict(
                {
                    ("fleet", "teacher"): torch.tensor([[[0], [0]], [[1], [-1]]]),
                    ("fleet", "idle"): torch.tensor(idle).reshape(2, 2, 1),
                    ("fleet", "reset_done"): torch.zeros(2, 2, 1, dtype=torch.bool),
                    ("mix", "source"): torch.tensor(source).reshape(2, 2, 1),
                    ("next", "reward"): torch.ones(2, 2, 1),
                },
                [2, 2],
            )
        )
        row = tally.result()
        expected = min(acted, 3)  # the unattended row (-1) never counts
        assert row["fleet_human_actions"] == 3 and row["fleet_acted_steps"] == expected
        assert row["fleet_rohe_acted"] == pytest.approx(1.0 * 4 / (1 + expected))


class TestSweepParameters:
    @pytest.mark.parametrize(
        "label,expected",
        [
            ("cur:order=UC", ("cur", {"order": "UC"})),
            ("cur:order=C", ("cur", {"order": "C"})),
            (
                "cur:uncertainty_thresh=0.05,warmup_penalty=51",
                ("cur", {"uncertainty_thresh": 0.05, "warmup_penalty": 51}),
            ),
            ("cur:free_teachers=false", ("cur", {"free_teachers": False})),
            ("random:action_budget=300", ("random", {"action_budget": 300})),
            ("upms", ("upms", {})),
        ],
    )
    def test_strings_ints_and_bools_are_kept(self, label, expected):
        assert load_sweep().parse_priority(label) == expected

    @pytest.mark.parametrize(
        "label,match",
        [
            ("cur:order=XY", "order"),
            ("cur:colour=1", "colour"),
            ("fifo", "fifo"),
            ("cur:order", "NAME=VALUE"),
            ("random:std_dev=-1", "std_dev"),
        ],
    )
    def test_bad_labels_are_named(self, label, match):
        with pytest.raises(ValueError, match=match):
            load_sweep().parse_priority(label)

    @pytest.mark.parametrize(
        "flags,match",
        [
            (["--priorities", "cur:order=XY"], "--priorities"),
            (["--teachers", "0"], "--teachers"),
            (["--match-budget", "cur:colour=1"], "--match-budget"),
            (["--seeds", "0"], "--seeds"),
        ],
    )
    def test_bad_flags_exit_2_and_write_nothing(self, tmp_path, monkeypatch, capsys, flags, match):
        out = tmp_path / "sweep"
        monkeypatch.setattr(sys, "argv", ["fleet_sweep.py", "--out", str(out), *flags])
        with pytest.raises(SystemExit) as stop:
            load_sweep().main()
        assert stop.value.code == 2 and match in capsys.readouterr().err
        assert not out.exists()

    def test_the_reference_rows_and_a_budget_matched_random_run(self, tmp_path):
        """Fleet-EnsembleDAgger (order UC) and BC (order C) run; the matched random gets, per
        seed, the steps a human acted in the matched priority's mixed episodes."""
        sweep = load_sweep()
        args = {
            "env": "lane",
            "threads": 1,
            "robots": 4,
            "episodes": 2,
            "horizon": 8,
            "epochs": 1,
            "ray": 0,
            "min_time": 2,
            "reset_time": 2,
            "algorithm": "upms-risk",
            "teleoperate": True,
        }
        rows = {
            p: sweep.run_one(args, p, 2, 0, tmp_path / p.replace(":", "-"))
            for p in ("cur:order=UC", "cur:order=C", "upms")
        }
        for row in rows.values():
            assert row["acted_mixed"] == row["human_actions_mixed"]  # teleoperated
            assert row["demo_human_actions"] == 2 * 8  # episode 0, out of the mixed ROHE
        budget = rows["upms"]["acted_mixed"]
        matched = sweep.run_one(args, "random", 2, 0, tmp_path / "random", budget, "random (m)")
        assert matched["priority"] == "random (m)" and matched["budget"] == budget
