"""The conformal UPMS rule and its online quantile (IQT), and the risk rule on top of it:
the update's arithmetic, the long-run coverage it guarantees, the label probability it
weighs, the calibrated U_L, bad input, and runs through the real trainer (in process and with
worker processes)."""

import functools
import importlib.util
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import TransformedEnv

from torchrl_upms import BackendConfig, keys
from torchrl_upms.envs import LaneFollowingEnv
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.envs.make import make_env, make_teacher
from torchrl_upms.fleet import FleetPolicy, FleetTeacher
from torchrl_upms.human.input import ScriptedInput
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.human.teacher import HumanTeacher
from torchrl_upms.mixing import ConformalRationalMixPolicy, RiskRationalMixPolicy
from torchrl_upms.mixing.conformal import CONFORMAL_EPS, CONFORMAL_K
from torchrl_upms.mixing.decision import confidence
from torchrl_upms.mixing.quantile_tracking import IntermittentQuantileTracker
from torchrl_upms.modules.explorers import UniformExplorer
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher, teacher_state_primer
from torchrl_upms.record.reports import read_metrics_csv, write_metrics_csv
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer

N = 2000


def teacher(attending: bool, action: float = 0.0):
    """A teacher giving ``action`` everywhere, attending (U_T = 0) or absent (inf)."""
    u = 0.0 if attending else float("inf")
    return TensorDictModule(
        lambda obs: (torch.full((*obs.shape[:-1], 2), action), torch.full((*obs.shape[:-1], 1), u)),
        in_keys=["observation"],
        out_keys=[keys.TEACHER_ACTION, keys.TEACHER_UNCERTAINTY],
    )


def learner(sigma: float, action: float = 0.0):
    """A learner at ``action`` with standard deviation ``sigma`` on both action dims."""

    def run(obs):
        shape = obs.shape[:-1]
        variance = torch.full((*shape, 2), sigma**2)
        return torch.full((*shape, 2), action), variance.mean(-1, keepdim=True), variance

    return TensorDictModule(
        run,
        in_keys=["observation"],
        out_keys=[keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY, keys.LEARNER_VARIANCE],
    )


def rows(n=N):
    return TensorDict({"observation": torch.zeros(n, 3)}, [n])


class TestQuantileTracker:
    @pytest.mark.parametrize("score,expected", [(3.0, 1.0 + 0.5 * 0.9), (0.5, 1.0 - 0.5 * 0.1)])
    def test_a_miss_moves_q_up_a_cover_down(self, score, expected):
        tracker = IntermittentQuantileTracker(alpha=0.1, lr=0.5, q_init=1.0)
        out = tracker.step(torch.tensor([[score]]), torch.tensor([[True]]), torch.ones(1, 1))
        assert bool(out["miss"]) == (score > 1.0)
        assert float(tracker.current()) == pytest.approx(expected)

    @pytest.mark.parametrize("p,weight", [(0.5, 2.0), (0.01, 10.0)])
    def test_the_update_is_weighted_by_one_over_p_clipped(self, p, weight):
        tracker = IntermittentQuantileTracker(alpha=0.1, lr=0.5, q_init=1.0, max_weight=10.0)
        out = tracker.step(torch.tensor([[3.0]]), torch.tensor([[True]]), torch.full((1, 1), p))
        assert float(out["weight"]) == pytest.approx(weight)
        assert float(tracker.current()) == pytest.approx(1.0 + 0.5 * weight * 0.9)

    def test_unlabelled_rows_change_nothing(self):
        tracker = IntermittentQuantileTracker()
        out = tracker.step(
            torch.full((4, 1), 9.0), torch.zeros(4, 1, dtype=torch.bool), torch.zeros(4, 1)
        )
        assert float(tracker.current()) == 1.0 and not bool(out["miss"].any())
        assert float(out["weight"].abs().sum()) == 0.0

    def test_folding_a_batch_replaces_the_local_part(self):
        """In one process the policy's working q and the trainer's folded q are the same."""
        tracker = IntermittentQuantileTracker(alpha=0.1, lr=0.5)
        outs = [
            tracker.step(
                torch.full((2, 1), s), torch.ones(2, 1, dtype=torch.bool), torch.ones(2, 1)
            )
            for s in (3.0, 0.1, 2.0)
        ]
        working = float(tracker.current())
        batch = TensorDict(
            {
                keys.CONFORMAL_UPDATE: torch.stack([o["update"] for o in outs], 1),
                keys.CONFORMAL_WEIGHT: torch.stack([o["weight"] for o in outs], 1),
                keys.CONFORMAL_MISS: torch.stack([o["miss"] for o in outs], 1),
            },
            [2, 3],
        )
        tracker.observe(batch)
        assert float(tracker.current()) == pytest.approx(working, abs=1e-6)
        metrics = tracker.fit(None, None)
        assert metrics["conformal_labels_run"] == 6
        assert metrics["conformal_coverage_run"] == pytest.approx(1 / 3)  # one cover in three

    @pytest.mark.parametrize("alpha", [0.05, 0.1, 0.2])
    def test_long_run_weighted_coverage_is_one_minus_alpha(self, alpha):
        """A shifting score stream, labels asked with varying p: the weighted miscoverage of
        the labels tracks alpha (the telescoping bound, not a fitted tolerance)."""
        g = torch.Generator().manual_seed(0)
        lr = 2.0
        tracker = IntermittentQuantileTracker(alpha=alpha, lr=lr, q_init=1.0)
        steps, weighted, misses = 6_000, 0.0, 0.0
        for t in range(steps):
            scale = 1.0 if t < steps // 2 else 4.0  # a shift half-way
            score = torch.rand(1, 1, generator=g) * scale * 5
            p = 0.2 + 0.8 * torch.rand(1, 1, generator=g)
            labelled = torch.rand(1, 1, generator=g) < p
            out = tracker.step(score, labelled, p)
            weighted += float(out["weight"])
            misses += float(out["weight"] * out["miss"])
        q_range = 4 * 5 + lr * 5 + 1.0  # scores <= 20; a step moves q by at most lr * 5 (p >= 0.2)
        assert abs(misses / weighted - alpha) <= q_range / (lr * weighted) + 1e-9
        assert abs(misses / weighted - alpha) < 0.02

    @pytest.mark.parametrize(
        "kwargs,match",
        [
            ({"alpha": 0.0}, "alpha"),
            ({"alpha": 1.0}, "alpha"),
            ({"lr": 0.0}, "lr"),
            ({"q_init": -1.0}, "q_init"),
            ({"max_weight": 0.5}, "max_weight"),
        ],
    )
    def test_bad_arguments_are_named(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            IntermittentQuantileTracker(**kwargs)

    def test_a_label_with_zero_probability_is_refused(self):
        tracker = IntermittentQuantileTracker()
        with pytest.raises(ValueError, match="p_label > 0"):
            tracker.step(torch.ones(1, 1), torch.ones(1, 1, dtype=torch.bool), torch.zeros(1, 1))


class TestConformalRule:
    @pytest.mark.parametrize("sigma,tau", [(0.01, 0.1), (0.05, 0.1), (0.2, 0.4)])
    def test_u_l_is_the_interval_relative_to_tau(self, sigma, tau):
        policy = ConformalRationalMixPolicy(teacher(True), learner(sigma), tau=tau)
        td = policy(rows(8))
        expected = sigma / tau  # q = 1 before any label
        torch.testing.assert_close(td["conformal", "uncertainty"], torch.full((8, 1), expected))
        alpha_l = confidence(torch.tensor(expected), CONFORMAL_K)
        torch.testing.assert_close(td["mix", "alpha_learner"], torch.full((8, 1), float(alpha_l)))

    @pytest.mark.parametrize("sigma,called", [(0.05, False), (0.11, True)])
    def test_an_absent_teacher_is_called_in_where_the_interval_reaches_tau(self, sigma, called):
        torch.manual_seed(0)
        policy = ConformalRationalMixPolicy(teacher(False), learner(sigma), tau=0.1)
        td = policy(rows(64))
        assert bool(td["mix", "impossible"].all()) == called
        assert bool((td["mix", "source"] == keys.SOURCE_TEACHER).all()) == called
        assert CONFORMAL_EPS == pytest.approx(0.2)

    def test_labels_move_q_and_record_the_miss(self):
        torch.manual_seed(0)
        policy = ConformalRationalMixPolicy(teacher(True, action=1.0), learner(0.1), tau=1.0)
        td = policy(rows(256))  # every teacher label misses: |1 - 0| / 0.1 = 10 > q = 1
        acted = td["mix", "source"] == keys.SOURCE_TEACHER
        assert bool((td["conformal", "miss"] == acted).all())
        assert float(policy.tracker.current()) > 1.0
        weight, p_teacher = td["conformal", "weight"][acted], td["mix", "p_teacher"][acted]
        torch.testing.assert_close(weight, 1 / p_teacher)

    @pytest.mark.parametrize("explore_weight", ["chosen", "confidence"])
    def test_the_label_probability_is_the_teachers_acting_frequency(self, explore_weight):
        """With UA-RS the teacher also acts as E': the weight's p matches what happens."""
        torch.manual_seed(0)
        spec = Bounded(-1.0, 1.0, shape=(2,))
        policy = ConformalRationalMixPolicy(
            teacher(True),
            learner(0.03),
            tau=0.1,
            explorer=UniformExplorer(spec),
            explore_weight=explore_weight,
            lr=1e-9,
        )
        td = policy(rows(20_000))
        acted = (td["mix", "source"] == keys.SOURCE_TEACHER).float()
        p = 1 / td["conformal", "weight"][acted.bool()][0]
        assert float(acted.mean()) == pytest.approx(float(p), abs=0.01)

    def test_episode_zero_calibrates_nothing(self):
        policy = ConformalRationalMixPolicy(
            teacher(True, 1.0), learner(0.1), tau=1.0, teacher_first_episode=True
        )
        policy.set_episode(0)
        td = policy(rows(16))
        assert float(policy.tracker.current()) == 1.0 and not bool(td["conformal", "miss"].any())

    def test_bad_input_is_named(self):
        with pytest.raises(ValueError, match="query"):
            ConformalRationalMixPolicy(teacher(True), learner(0.1), query="attentive")
        with pytest.raises(ValueError, match="tau"):
            ConformalRationalMixPolicy(teacher(True), learner(0.1), tau=0.0)
        with pytest.raises(ValueError, match="gate_ratio"):
            ConformalRationalMixPolicy(teacher(True), learner(0.1), graded=True)
        no_variance = TensorDictModule(
            lambda obs: (torch.zeros(*obs.shape[:-1], 2), torch.zeros(*obs.shape[:-1], 1)),
            in_keys=["observation"],
            out_keys=[keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY],
        )
        with pytest.raises(KeyError, match="variance"):
            ConformalRationalMixPolicy(teacher(True), no_variance)(rows(2))

    def test_the_quantile_round_trips_a_state_dict(self):
        policy = ConformalRationalMixPolicy(teacher(True, 1.0), learner(0.1), tau=1.0)
        policy(rows(64))
        policy.tracker.observe(policy(rows(64)).unsqueeze(-1))
        clone = ConformalRationalMixPolicy(teacher(True, 1.0), learner(0.1), tau=1.0)
        clone.load_state_dict(policy.state_dict())
        assert float(clone.tracker.current()) == float(policy.tracker.q)


class TestRiskRule:
    def make(self, risk_level=0.5):
        return RiskRationalMixPolicy(
            teacher(False),
            learner(0.01),
            tau=0.1,
            risk_level=risk_level,
            observation_spec=Composite(observation=Unbounded(shape=(3,))),
            action_spec=Bounded(-1.0, 1.0, shape=(2,)),
        )

    @pytest.mark.parametrize("risk,called", [(0.1, False), (0.6, True)])
    def test_a_confident_but_risky_learner_calls_the_teacher_in(self, risk, called):
        torch.manual_seed(0)
        policy = self.make(risk_level=0.5)
        with torch.no_grad():  # a critic whose Q is 1 - risk everywhere
            last = policy.critic.net[-1]
            last.weight.zero_()
            last.bias.fill_(float(torch.logit(torch.tensor(1.0 - risk))))
        td = policy(rows(32))
        torch.testing.assert_close(
            td["conformal", "uncertainty"], torch.full((32, 1), max(0.1, risk / 0.5))
        )
        assert bool((td["mix", "source"] == keys.SOURCE_TEACHER).all()) == called

    def test_bad_risk_level_is_named(self):
        with pytest.raises(ValueError, match="risk_level"):
            self.make(risk_level=0.0)


def lane_trainer(tmp_path, name, backend=None, **kwargs):
    torch.manual_seed(0)
    if backend is None:
        env = TransformedEnv(
            LaneFollowingEnv("udem1", num_envs=2, obs="state", seed=0), teacher_state_primer()
        )
    else:  # worker processes make their own env
        env = functools.partial(make_env, "lane", "udem1", num_envs=1, obs="state", seed=0)
    return InteractiveTrainer(
        env,
        make_teacher("lane", "udem1"),
        make_state_learner(STATE_DIM),
        name,
        episodes=3,
        horizon=64,
        epochs=2,
        progress=False,
        log_dir=tmp_path / "logs",
        backend=backend,
        **kwargs,
    )


class TestThroughTheTrainer:
    @pytest.mark.parametrize("name,repeats", [("upms-conformal", 2), ("upms-risk", 1)])
    def test_coverage_is_reported_and_runs_repeat(self, tmp_path, name, repeats):
        runs = []
        for i in range(repeats):
            t = lane_trainer(tmp_path / str(i), name)
            runs.append(t.train())
            t.close()
        first, second = runs[0], runs[-1]
        assert [r["interventions"] for r in first] == [r["interventions"] for r in second]
        assert [r["conformal_q"] for r in first] == [r["conformal_q"] for r in second]
        last = first[-1]
        assert last["conformal_labels_run"] > 0
        assert 0.0 <= last["conformal_coverage_run"] <= 1.0
        assert last["conformal_q"] != 1.0  # the labels moved it
        assert first[0]["conformal_labels_run"] == 0  # the teacher's episode calibrates nothing
        path = write_metrics_csv(first, tmp_path / "metrics.csv")  # the coverage is kept there
        written = read_metrics_csv(path)
        assert float(written[-1]["conformal_coverage_run"]) == pytest.approx(
            last["conformal_coverage_run"]
        )

    @pytest.mark.slow
    def test_worker_processes_fold_into_the_trainers_quantile(self, tmp_path):
        backend = BackendConfig(backend="process", num_collectors=2, max_frames_per_batch=16)
        t = lane_trainer(tmp_path, "upms-conformal", backend=backend)
        rows_ = t.train()
        t.close()
        policy = t.policy
        labels = sum(r["conformal_labels_episode"] for r in rows_)
        assert labels == rows_[-1]["conformal_labels_run"] > 0
        assert float(policy.tracker.q) == pytest.approx(rows_[-1]["conformal_q"])
        assert float(policy.tracker.q) != 1.0


def person(held_polls=(), polls=64):
    """A real HumanTeacher on a scripted device: the takeover held on ``held_polls`` only."""
    device = ScriptedInput.hold(held_polls, command=(1.0, 0.0), total=polls, when_done="neutral")
    return HumanTeacher(device, CommandMapping.lane())


class TestIntermittentTeacher:
    """A person labels only where they gave a command: the tracker learns from nothing else."""

    @pytest.mark.parametrize("held", [False, True])
    def test_only_given_commands_move_q(self, held):
        torch.manual_seed(0)
        steps = 8
        teacher = person(range(steps) if held else (), polls=steps)
        policy = ConformalRationalMixPolicy(teacher, learner(0.5), tau=0.1)  # U_L = 5: impossible
        outs = [policy(rows(1)) for _ in range(steps)]
        acted = torch.cat([o["mix", "source"] == keys.SOURCE_TEACHER for o in outs])
        weight = torch.cat([o["conformal", "weight"] for o in outs])
        assert bool(acted.all())  # the rule gave the person every row, held or not
        assert bool((weight > 0).all()) == held and bool((weight > 0).any()) == held
        assert (float(policy.tracker.current()) != 1.0) == held

    @pytest.mark.parametrize("name", ["upms-conformal", "upms-risk"])
    def test_through_the_trainer_a_person_who_never_drives_labels_nothing(self, tmp_path, name):
        torch.manual_seed(0)
        env = TransformedEnv(
            LaneFollowingEnv("udem1", num_envs=1, obs="state", seed=0), teacher_state_primer()
        )
        trainer = InteractiveTrainer(
            env,
            person(),
            make_state_learner(STATE_DIM),
            make_algorithm(name, tau=0.01),
            episodes=2,
            horizon=16,
            epochs=1,
            progress=False,
            log_dir=tmp_path / "logs",
        )
        rows_ = trainer.train()
        trainer.close()
        last = rows_[-1]
        assert last["learner_steps"] < 16  # the rule called the person in (tau = 0.01)
        assert last["interventions"] == 0 and last["conformal_labels_run"] == 0
        assert last["conformal_q"] == 1.0

    @pytest.mark.parametrize("teachers", [1, 3])
    def test_on_a_fleet_only_attended_rows_are_labels(self, teachers):
        """The rule calls an absent teacher in on every robot (U_L = 5 > 1); the fleet attends
        ``teachers`` of 6: the other robots' rows run the learner and move nothing."""
        torch.manual_seed(0)
        script = GatedTeacher(
            lambda td: torch.ones(*td.batch_size, 2),
            lambda td: torch.ones(*td.batch_size, 1, dtype=torch.bool),
            sticky=False,
        )
        fleet = FleetTeacher(script, num_robots=6, num_teachers=teachers, priority="random")
        policy = FleetPolicy(ConformalRationalMixPolicy(fleet, learner(0.5), tau=0.1))
        td = TensorDict({"observation": torch.zeros(6, 3), **fleet.initial_state(6)}, [6])
        out = policy(td)
        attended = out["fleet", "teacher"] >= 0
        assert int(attended.sum()) == teachers
        assert bool(((out["conformal", "weight"] > 0) == attended).all())
        assert int(out["teacher", "queried"].sum()) == teachers


class TestAudit:
    """A random share of the learner's own steps is labelled: coverage where the learner drives."""

    @pytest.mark.parametrize("audit", [0.1, 0.25])
    def test_a_share_of_learner_steps_is_labelled_with_weight_one_over_p(self, audit):
        torch.manual_seed(0)
        policy = ConformalRationalMixPolicy(
            teacher(False, 1.0), learner(0.01), tau=1.0, audit=audit, lr=1e-9
        )
        td = policy(rows(20_000))
        audited = td["conformal", "audit"]
        assert bool((td["mix", "source"] == keys.SOURCE_LEARNER).all())  # the learner drives
        assert float(audited.float().mean()) == pytest.approx(audit, abs=0.01)
        assert torch.equal(td["teacher", "queried"], audited)  # each one a query
        torch.testing.assert_close(
            td["conformal", "weight"][audited],
            torch.full_like(td["conformal", "weight"][audited], 1 / audit),
        )
        torch.testing.assert_close(td["action"], torch.zeros_like(td["action"]))  # still ran
        assert bool((td["teacher", "action"][audited.squeeze(-1)] == 1.0).all())

    @pytest.mark.parametrize("teacher_action,coverage", [(1.0, 0.0), (0.0, 1.0)])
    def test_the_learners_own_coverage_is_reported_beside_the_labels(
        self, teacher_action, coverage
    ):
        torch.manual_seed(0)
        policy = ConformalRationalMixPolicy(
            teacher(False, teacher_action), learner(0.01), tau=1.0, audit=0.5, max_weight=2.0
        )
        policy.tracker.observe(policy(rows(400)).unsqueeze(-1))
        metrics = policy.tracker.fit(None, None)
        assert metrics["conformal_audit_labels_run"] == metrics["conformal_labels_run"] > 100
        assert metrics["conformal_audit_coverage_run"] == coverage
        assert metrics["conformal_interval_calls_episode"] == 0  # sigma / tau = 0.01: never

    def test_the_label_probability_counts_the_rule_and_the_audit(self):
        torch.manual_seed(0)
        policy = ConformalRationalMixPolicy(
            teacher(True), learner(0.03), tau=0.1, audit=0.2, lr=1e-9
        )
        td = policy(rows(4_000))
        labelled = td["conformal", "weight"] > 0
        p = td["mix", "p_teacher"][labelled]
        torch.testing.assert_close(td["conformal", "weight"][labelled], 1 / (p + (1 - p) * 0.2))

    def test_the_interval_calls_are_counted_per_episode(self):
        torch.manual_seed(0)
        policy = ConformalRationalMixPolicy(teacher(False), learner(0.5), tau=0.1)  # impossible
        policy.tracker.observe(policy(rows(32)).unsqueeze(-1))
        metrics = policy.tracker.fit(None, None)
        assert metrics["conformal_interval_calls_episode"] == 32
        assert metrics["conformal_interval_share_episode"] == 1.0
        assert policy.tracker.fit(None, None)["conformal_interval_calls_episode"] == 0

    @pytest.mark.parametrize(
        "kwargs,error,match",
        [
            ({"audit": -0.1}, ValueError, "audit"),
            ({"audit": 1.0}, ValueError, "audit"),
            ({"audit": "0.1"}, TypeError, "audit"),
            ({"audit": 0.05}, ValueError, "max_weight"),
            ({"audit": 0.1, "query": "every"}, ValueError, "audit"),
            ({"release_on_gate": "yes"}, TypeError, "release_on_gate"),
            ({"release_on_gate": True}, ValueError, "gate"),
        ],
    )
    def test_bad_input_is_named(self, kwargs, error, match):
        with pytest.raises(error, match=match):
            ConformalRationalMixPolicy(teacher(True), learner(0.1), **kwargs)

    def test_through_the_trainer(self, tmp_path):
        t = lane_trainer(tmp_path, make_algorithm("upms-conformal", audit=0.1))
        rows_ = t.train()
        t.close()
        last = rows_[-1]
        audits = sum(r["conformal_audit_labels_episode"] for r in rows_)
        assert audits == last["conformal_audit_labels_run"] > 0
        assert 0.0 <= last["conformal_audit_coverage_run"] <= 1.0
        assert last["conformal_labels_run"] >= audits
        assert sum(r["interventions"] for r in rows_[1:]) >= audits  # the audits are queries
        assert "conformal_interval_calls_episode" in last

    @pytest.mark.parametrize(
        "params,match", [({"audit": 1.5}, "audit"), ({"release_on_gate": 1}, "release_on_gate")]
    )
    def test_bad_input_through_the_trainer_writes_no_file(self, tmp_path, params, match):
        with pytest.raises((ValueError, TypeError), match=match):
            lane_trainer(tmp_path, make_algorithm("upms-conformal", **params))
        assert not [p for p in tmp_path.rglob("*") if p.is_file()]  # the logger's empty folders


class TestReleaseOnGate:
    """A sticky teacher attends while in control: without release_on_gate, UA-RPM keeps it
    past its gate (p_T = 1 / (1 + alpha_L)); with it, its gate decides."""

    @pytest.mark.parametrize("release,expected", [(False, True), (True, False)])
    def test_the_tail_past_the_gate(self, release, expected):
        torch.manual_seed(0)
        gated = GatedTeacher(
            lambda td: torch.ones(*td.batch_size, 2),
            lambda td: torch.zeros(*td.batch_size, 1, dtype=torch.bool),
            sticky=True,
        )
        policy = ConformalRationalMixPolicy(
            gated, learner(0.01), tau=1.0, handback="sticky", release_on_gate=release
        )
        td = rows(2_000)
        td.set(keys.TEACHER_IN_CONTROL, torch.ones(2_000, 1, dtype=torch.bool))
        out = policy(td)
        teacher_share = float((out["mix", "source"] == keys.SOURCE_TEACHER).float().mean())
        assert (teacher_share > 0.3) == expected
        if release:
            assert teacher_share == 0.0


def load_frontier():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "frontier.py"
    spec = importlib.util.spec_from_file_location("frontier", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


class TestFrontierParams:
    """benchmarks/frontier.py --params: given to every rule that takes them, checked first."""

    @pytest.mark.parametrize(
        "name,expected", [("upms-conformal", {"audit": 0.1}), ("hg-dagger", {})]
    )
    def test_only_rules_that_take_them_get_them(self, name, expected):
        assert load_frontier().rule_params(name, {"audit": 0.1}) == expected

    @pytest.mark.parametrize(
        "params,match",
        [
            ("audit=1.5", "audit"),
            ("audit=0.05", "max_weight"),
            ("audit", "NAME=VALUE"),
            ("release_on_gate=1", "release_on_gate"),
            ("audit=0.1,threshold=3", "only some"),
        ],
    )
    def test_bad_params_exit_2_before_any_file(self, tmp_path, monkeypatch, capsys, params, match):
        out = tmp_path / "frontier"
        argv = [
            "frontier.py",
            "--env",
            "lane",
            "--obs",
            "state",
            "--grid",
            "hg-dagger=1 upms-conformal=0.4",
            "--params",
            params,
            "--out",
            str(out),
        ]
        monkeypatch.setattr(sys, "argv", argv)
        with pytest.raises(SystemExit) as stop:
            load_frontier().main()
        assert stop.value.code == 2 and match in capsys.readouterr().err
        assert not out.exists()

    def test_a_late_teacher_only_on_the_lane_envs(self, tmp_path, monkeypatch, capsys):
        out = tmp_path / "frontier"
        argv = ["frontier.py", "--env", "pendulum", "--late-teacher", "--out", str(out)]
        monkeypatch.setattr(sys, "argv", argv)
        with pytest.raises(SystemExit) as stop:
            load_frontier().main()
        assert stop.value.code == 2 and "--late-teacher" in capsys.readouterr().err
        assert not out.exists()
