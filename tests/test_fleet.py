"""Fleet teaching (issue 24): the allocation's rules, the priorities, bad input, the metrics,
and a fleet run through the trainer on LaneFollowingEnv."""

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_upms import InteractiveTrainer, keys
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.envs import PurePursuitTeacher, make_env
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.fleet import (
    FleetPolicy,
    FleetTally,
    FleetTeacher,
    Priority,
    allocate,
    fleet_step,
    make_priority,
    rohe,
    run_totals,
    with_fleet_state,
)
from torchrl_upms.fleet.priorities import lexicographic
from torchrl_upms.fleet.priority_registry import PriorityContext
from torchrl_upms.human.simulated import SimulatedHuman
from torchrl_upms.mixing import BetaMixPolicy, RationalMixPolicy, rational_weights
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher
from torchrl_upms.record.reports import read_metrics_csv, write_metrics_csv

INF = float("-inf")


def free_state(n):
    return torch.full((n,), -1), torch.zeros(n, dtype=torch.long), torch.zeros(n, dtype=torch.bool)


def context(n, m=2, u_l=None, u_t=None, blocked=None, policy=None, seed=0):
    return PriorityContext(
        u_teacher=torch.zeros(n) if u_t is None else u_t,
        u_learner=torch.zeros(n) if u_l is None else u_l,
        blocked=torch.zeros(n, dtype=torch.bool) if blocked is None else blocked,
        num_teachers=m,
        policy=policy,
        generator=torch.Generator().manual_seed(seed),
    )


def script(sticky=False):
    return GatedTeacher(
        lambda td: -td["observation"][..., :2],
        lambda td: td["observation"][..., :1] > 0,
        sticky=sticky,
    )


class Fixed(Priority):
    def __init__(self, values):
        super().__init__()
        self.values = torch.as_tensor(values, dtype=torch.float32)

    def forward(self, tensordict, context):
        return self.values.clone()


class TestAllocation:
    @pytest.mark.parametrize("m", [1, 2, 3])
    def test_top_priority_first_and_at_most_m(self, m):
        priority = torch.tensor([0.3, 0.9, 0.1, 0.5, 0.7])
        out = allocate(priority, *free_state(5), num_teachers=m, min_time=5)
        expected = torch.argsort(priority, descending=True)[:m]
        assert set((out >= 0).nonzero().flatten().tolist()) == set(expected.tolist())
        assert sorted(out[out >= 0].tolist()) == list(range(m))  # each teacher once

    def test_robots_wanting_none_get_none(self):
        priority = torch.tensor([INF, 0.2, INF, INF])
        out = allocate(priority, *free_state(4), num_teachers=3, min_time=0)
        assert out.tolist() == [-1, 0, -1, -1]

    @pytest.mark.parametrize("t_t", [1, 3, 5])
    def test_a_teacher_stays_t_t_steps(self, t_t):
        teacher = torch.tensor([0, -1, -1])
        for spent in range(t_t + 1):
            attended = torch.tensor([spent, 0, 0])
            out = allocate(
                torch.tensor([0.0, 1.0, 0.5]),
                teacher,
                attended,
                torch.zeros(3, dtype=torch.bool),
                num_teachers=1,
                min_time=t_t,
            )
            assert out.tolist() == ([0, -1, -1] if spent < t_t else [-1, 0, -1])

    def test_no_teacher_is_moved_off_a_robot_being_reset(self):
        teacher = torch.tensor([0, -1])
        blocked = torch.tensor([True, False])
        out = allocate(
            torch.tensor([INF, 9.0]),
            teacher,
            torch.tensor([50, 0]),
            blocked,
            num_teachers=1,
            min_time=1,
        )
        assert out.tolist() == [0, -1]

    def test_a_teacher_on_a_top_robot_stays_there(self):
        teacher = torch.tensor([-1, 1, 0])
        out = allocate(
            torch.tensor([0.9, 0.8, 0.1]),
            teacher,
            torch.tensor([0, 9, 9]),
            torch.zeros(3, dtype=torch.bool),
            num_teachers=2,
            min_time=2,
        )
        assert out.tolist() == [0, 1, -1]  # teacher 1 keeps robot 1, teacher 0 moves to robot 0


class TestHardReset:
    @pytest.mark.parametrize("t_r", [1, 2, 5])
    def test_a_robot_idles_until_a_teacher_spent_t_r_steps(self, t_r):
        teacher, attended = torch.tensor([-1, -1]), torch.zeros(2, dtype=torch.long)
        reset_left = torch.tensor([t_r, 0])
        idle_steps = 0
        for _ in range(t_r + 3):
            step = fleet_step(
                torch.tensor([1.0, 0.5]),
                teacher,
                attended,
                reset_left,
                num_teachers=1,
                min_time=1,
            )
            idle_steps += int(step.idle[0])
            teacher, attended, reset_left = step.teacher, step.attended, step.reset_left
            if step.reset_done[0]:
                assert idle_steps == t_r and int(step.teacher[0]) == 0
        assert idle_steps == t_r and int(reset_left[0]) == 0

    def test_an_unattended_blocked_robot_owes_its_steps(self):
        step = fleet_step(
            torch.tensor([INF, 1.0]),
            torch.tensor([-1, -1]),
            torch.zeros(2, dtype=torch.long),
            torch.tensor([3, 0]),
            num_teachers=1,
            min_time=1,
        )
        assert step.idle.tolist() == [True, False] and step.reset_left.tolist() == [3, 0]


class TestPriorities:
    def test_random_is_seeded_and_in_unit_interval(self):
        prio = make_priority("random")
        a, b = prio(None, context(6, seed=3)), prio(None, context(6, seed=3))
        assert torch.equal(a, b) and bool(((a >= 0) & (a < 1)).all())

    def test_lexicographic_order(self):
        first, second = torch.tensor([1.0, 0.0, 1.0, 0.0]), torch.tensor([0.0, 5.0, 3.0, 1.0])
        rank = lexicographic([first, second], torch.zeros(4))
        assert rank.tolist() == [2.0, 1.0, 3.0, 0.0]

    @pytest.mark.parametrize("cv_thresh,expected_first", [(1.0, {0, 2}), (0.5, {0})])
    def test_cur_constraint_first_capped(self, cv_thresh, expected_first):
        prio = make_priority("cur", order="CU", cv_thresh=cv_thresh)
        blocked = torch.tensor([True, False, True, False])
        u_l = torch.tensor([0.0, 0.9, 0.0, 0.1])  # robot 3 under the threshold: wants none
        out = prio(None, context(4, m=2, u_l=u_l, blocked=blocked))
        k = len(expected_first)
        assert set(torch.topk(out, k).indices.tolist()) == expected_first
        assert out[3] == INF and torch.isfinite(out[1])
        if cv_thresh < 1:
            assert out[2] == INF  # past the cap its C counts 0, and its U is 0

    def test_thrifty_z_scores_by_hand(self):
        prio = make_priority("thrifty", alpha_weight=0.0, threshold=0.0)
        u_l = torch.tensor([0.0, 1.0, 2.0, 3.0])
        out = prio(None, context(4, u_l=u_l))
        z = (u_l - u_l.mean()) / (u_l.std(unbiased=False) + 1e-4)
        assert (out > INF).tolist() == (z > 0).tolist()
        assert torch.argmax(out) == 3

    def test_upms_is_the_rules_p_teacher(self):
        learner = make_state_learner(3)
        policy = RationalMixPolicy(script(), learner, k=20.0)
        u_t, u_l = torch.tensor([0.0, 0.0, math.inf]), torch.tensor([0.01, 0.1, 0.01])
        td = TensorDict({}, [3])
        prio = make_priority("upms")
        prio.bind(policy)
        out = prio(td, context(3, u_l=u_l, u_t=u_t, policy=policy))
        p = rational_weights(u_t, u_l, 20.0, policy.eps)[2]
        assert torch.allclose(out[:2], p[:2]) and out[2] == INF  # p_T = 0: wants none

    def test_conformal_reads_the_calibrated_uncertainty(self):
        class Calibrated:
            def calibrated_uncertainty(self, td):
                return torch.tensor([[0.5], [1.5], [3.0]])

        prio = make_priority("conformal")
        out = prio(TensorDict({}, [3]), context(3, policy=Calibrated()))
        assert out.tolist() == [INF, 1.5, 3.0]


class TestBadInput:
    @pytest.mark.parametrize(
        "kwargs,error,match",
        [
            ({"num_teachers": 9}, ValueError, r"num_teachers \(M\) must be <= .*N = 8.*got 9"),
            ({"num_teachers": 0}, ValueError, r"num_teachers \(M\) must be >= 1, got 0"),
            ({"min_time": -1}, ValueError, r"min_time \(t_T\) must be >= 0, got -1"),
            ({"reset_time": -2}, ValueError, r"reset_time \(t_R\) must be >= 0, got -2"),
            ({"priority": "fifo"}, ValueError, "Unknown fleet priority 'fifo'"),
        ],
    )
    def test_named_before_any_work(self, kwargs, error, match):
        with pytest.raises(error, match=match):
            FleetTeacher(script(), **{"num_robots": 8, "num_teachers": 2, **kwargs})

    @pytest.mark.parametrize(
        "values,match",
        [([0.1, math.nan, 0.3], "returned NaN on 1 of 3"), ([0.1, 0.2], r"shape \[2\]")],
    )
    def test_a_bad_priority_output_is_named(self, values, match):
        fleet = FleetTeacher(script(), num_robots=3, num_teachers=1, priority=Fixed(values))
        policy = FleetPolicy(BetaMixPolicy(fleet, make_state_learner(3)))
        td = TensorDict({"observation": torch.ones(3, 3), **fleet.initial_state(3)}, [3])
        with pytest.raises(ValueError, match=match):
            policy(td)

    def test_a_priority_needing_a_critic_is_named_at_build(self):
        fleet = FleetTeacher(script(), num_robots=3, num_teachers=1, priority="cur")
        with pytest.raises(
            ValueError, match="'cur' reads a safety critic.*order='CU'.*RationalMixPolicy"
        ):
            FleetPolicy(RationalMixPolicy(fleet, make_state_learner(3)))

    def test_a_policy_without_a_fleet_is_refused(self):
        with pytest.raises(TypeError, match="built on a FleetTeacher"):
            FleetPolicy(BetaMixPolicy(script(), make_state_learner(3)))


class TestFleetPolicy:
    def carried(self, td):
        keep = [keys.FLEET_TEACHER, keys.FLEET_ATTENDED, keys.FLEET_RESET_LEFT]
        return TensorDict({k: td.get(k) for k in keep}, td.batch_size)

    @pytest.mark.parametrize("t_r", [0, 3])
    def test_violation_idles_the_robot_with_a_no_op_and_no_label(self, t_r):
        torch.manual_seed(0)
        cur = make_priority("cur", order="CU", uncertainty_thresh=0.0)  # the reset first
        fleet = FleetTeacher(
            script(), num_robots=4, num_teachers=1, priority=cur, min_time=1, reset_time=t_r
        )
        policy = FleetPolicy(BetaMixPolicy(fleet, make_state_learner(3), p=1.0))
        obs = torch.ones(4, 3)
        td = TensorDict({"observation": obs, **fleet.initial_state(4)}, [4])
        td.set(keys.OUT_OF_BOUNDS, torch.tensor([[True], [False], [False], [False]]))
        idle_steps = 0
        for _ in range(12):
            out = policy(td)
            idle = out.get(keys.FLEET_IDLE).reshape(-1)
            idle_steps += int(idle[0])
            assert int((out.get(keys.FLEET_TEACHER) >= 0).sum()) <= 1
            assert not bool((out.get(keys.TEACHER_QUERIED).reshape(-1) & idle).any())
            assert bool((out.get(keys.ACTION)[idle] == 0).all())
            labelled = out.get(keys.TEACHER_QUERIED).reshape(-1)
            assert bool((out.get(keys.FLEET_TEACHER).reshape(-1)[labelled] >= 0).all())
            td = TensorDict({"observation": obs, **self.carried(out)}, [4])
            td.set(keys.OUT_OF_BOUNDS, torch.zeros(4, 1, dtype=torch.bool))
        assert idle_steps == t_r

    def test_two_kinds_of_teacher_each_on_its_robots(self):
        clean = script()
        human = SimulatedHuman(clean, action_dim=2, noise_std=0.5, seed=0)
        fleet = FleetTeacher([clean, human], num_robots=3, priority=Fixed([2.0, 1.0, INF]))
        assert len(fleet.kinds) == 2 and fleet.num_teachers == 2
        policy = FleetPolicy(BetaMixPolicy(fleet, make_state_learner(3), p=1.0))
        td = TensorDict({"observation": torch.ones(3, 3), **fleet.initial_state(3)}, [3])
        out = policy(td)
        assert out.get(keys.FLEET_TEACHER).flatten().tolist() == [0, 1, -1]
        action = out.get(keys.TEACHER_ACTION)
        assert torch.equal(action[0], -torch.ones(2))  # the script's own action
        assert not torch.equal(action[1], -torch.ones(2))  # the simulated human's, noisy
        assert torch.equal(action[2], torch.zeros(2))  # no teacher there


class TestMetrics:
    def test_rohe_by_hand(self):
        # 2 robots, 1 teacher, 3 steps: rewards 1 per robot-step, the teacher on 2 robot-steps.
        batch = TensorDict(
            {
                keys.FLEET_TEACHER: torch.tensor([[[0], [0], [-1]], [[-1], [-1], [-1]]]),
                keys.FLEET_IDLE: torch.zeros(2, 3, 1, dtype=torch.bool),
                keys.FLEET_RESET_DONE: torch.zeros(2, 3, 1, dtype=torch.bool),
                ("next", "reward"): torch.ones(2, 3, 1),
            },
            [2, 3],
        )
        tally = FleetTally(num_teachers=1, num_robots=2)
        tally.add(batch)
        row = tally.result()
        assert row["fleet_rohe"] == pytest.approx(0.5 * 6 / 3) == rohe(6.0, 2, 1, 2)
        assert row["fleet_utilisation_teacher0"] == pytest.approx(2 / 3)
        assert row["fleet_successes"] is None

    def test_run_totals_accumulate(self):
        rows = [
            {
                "reward": 4.0,
                "fleet_human_actions": 1,
                "fleet_successes": 2,
                "fleet_teachers": 1,
                "num_envs": 2,
            }
        ]
        out = run_totals(rows, dict(rows[0]))
        assert out == {"fleet_cumulative_successes": 4, "fleet_run_rohe": 0.5 * 8.0 / 3}


def fleet_env_and_teacher(n=8, m=2, priority="upms", **kwargs):
    torch.manual_seed(0)
    env = make_env("lane", "udem1", num_envs=n, obs="state", seed=0)
    fleet = FleetTeacher(
        PurePursuitTeacher(env.base_env.map),
        num_robots=n,
        num_teachers=m,
        priority=priority,
        action_spec=env.action_spec_unbatched,
        **kwargs,
    )
    return with_fleet_state(env, fleet), fleet


class TestFleetRun:
    def test_collector_carries_the_allocation(self):
        env, fleet = fleet_env_and_teacher(priority="random", min_time=3)
        policy = FleetPolicy(BetaMixPolicy(fleet, make_state_learner(STATE_DIM), p=0.5))
        collector = InteractiveCollector(env, policy, horizon=16)
        try:
            (batch,) = list(collector.episode(1))
        finally:
            collector.shutdown()
        teacher = batch.get(keys.FLEET_TEACHER).squeeze(-1)  # [robots, T]
        attended = batch.get(keys.FLEET_ATTENDED).squeeze(-1)
        assert bool(((teacher >= 0).sum(0) <= 2).all())
        same = (teacher[:, 1:] == teacher[:, :-1]) & (teacher[:, 1:] >= 0)
        assert torch.equal(attended[:, 1:][same], attended[:, :-1][same] + 1)  # carried
        assert bool((attended[(teacher >= 0)] >= 1).all())
        queried = batch.get(keys.TEACHER_QUERIED).squeeze(-1)
        assert bool((teacher[queried] >= 0).all())

    @pytest.mark.parametrize("algorithm,priority", [("upms-ne", "upms"), ("dagger", "random")])
    def test_trainer_rows_and_metrics_csv(self, tmp_path, algorithm, priority):
        env, fleet = fleet_env_and_teacher(priority=priority)
        trainer = InteractiveTrainer(
            env,
            fleet,
            make_state_learner(STATE_DIM),
            algorithm,
            episodes=2,
            horizon=32,
            epochs=1,
            log_dir=str(tmp_path),
            progress=False,
        )
        rows = trainer.train()
        trainer.close()
        for row in rows:
            assert row["fleet_human_actions"] <= 2 * 32  # M teachers, 32 steps
            assert row["interventions"] <= row["fleet_human_actions"]
            assert row["rows_added"] == row["interventions"]  # labels only where attended
            assert 0 <= row["fleet_utilisation"] <= 1 and row["fleet_successes"] is None
            expected = rohe(row["reward"], row["fleet_human_actions"], 2, 8)
            assert row["fleet_rohe"] == pytest.approx(expected)
        assert rows[0]["fleet_human_actions"] == 64  # episode 0: both teachers demonstrate
        logged = {p.stem for p in tmp_path.rglob("*.csv")}  # the CSV logger: one per scalar
        assert {"fleet_rohe", "fleet_utilisation_teacher1", "fleet_run_rohe"} <= logged
        written = read_metrics_csv(write_metrics_csv(rows, tmp_path / "metrics.csv"))
        assert [float(r["fleet_rohe"]) for r in written] == [r["fleet_rohe"] for r in rows]
        assert [int(r["fleet_human_actions"]) for r in written][0] == 64
