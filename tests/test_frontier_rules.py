"""SafeDAgger, LazyDAgger, ThriftyDAgger, the calibrated UPMS and the models they train."""

import math

import pytest
import torch
from end_to_end import rule_params
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import TransformedEnv

from torchrl_upms import keys, teacher_state_primer
from torchrl_upms.envs.lane.env import STATE_DIM, LaneFollowingEnv
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.mixing import (
    CalibratedRationalMixPolicy,
    LazyDAggerPolicy,
    SafeDAggerPolicy,
    ThriftyDAggerPolicy,
)
from torchrl_upms.mixing.calibration import HALF, UncertaintyCalibration
from torchrl_upms.mixing.discrepancy import DiscrepancyClassifier
from torchrl_upms.mixing.episode_models import RowStore, episode_models
from torchrl_upms.mixing.safety_critic import SafetyCritic
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import GatedTeacher, graded_uncertainty
from torchrl_upms.trainers.algorithms import EXTENDED_ORDER, make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer

OBS_SPEC = Composite(observation=Unbounded(shape=(2,)))
ACTION_SPEC = Bounded(-1.0, 1.0, shape=(2,))


def teacher(sticky=False):
    """Acts +0.5 on both dims; attends where observation[0] > 0 (ratio: observation[0])."""
    return GatedTeacher(
        lambda td: torch.full((*td.batch_size, 2), 0.5),
        lambda td: td["observation"][..., 0] > 1.0,
        sticky=sticky,
        in_keys=["observation"],
        ratio=lambda td: td["observation"][..., :1].abs(),
    )


def batch(n=256, *, seed=0, queried=True, source=keys.SOURCE_TEACHER):
    """States x ~ U(-1, 1)^2; the learner is off by 1 where x[0] > 0, exact elsewhere."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, 2, generator=g) * 2 - 1
    expert = torch.zeros(n, 2)
    learner = torch.where(obs[:, :1] > 0, torch.ones(n, 2), expert)
    return TensorDict(
        {
            "observation": obs,
            keys.TEACHER_QUERIED: torch.full((n, 1), queried),
            keys.TEACHER_ACTION: expert,
            keys.LEARNER_ACTION: learner,
            keys.MIX_SOURCE: torch.full((n, 1), source),
            keys.ACTION: learner,
            ("next", "observation"): obs,
            ("next", keys.OUT_OF_BOUNDS): obs[:, :1] > 0.5,
            ("next", keys.DONE): torch.zeros(n, 1, dtype=torch.bool),
        },
        [n],
    )


class TestRowStore:
    @pytest.mark.parametrize("max_rows", [None, 5])
    def test_keeps_the_newest_rows_and_round_trips(self, max_rows):
        store = RowStore(max_rows)
        for i in range(3):
            store.add(TensorDict({"x": torch.arange(4.0) + 4 * i}, [4]))
        kept = store.all()["x"].tolist()
        assert kept == (list(range(12)) if max_rows is None else list(range(7, 12)))
        other = RowStore()
        other.load(store.state())
        assert other.all()["x"].tolist() == kept

    def test_bad_capacity_is_named(self):
        with pytest.raises(ValueError, match="max_rows"):
            RowStore(0)


def fixed_learner(off: float):
    """A learner off by ``off`` on both dims where observation[0] > 0, exact (0) elsewhere."""

    def act(obs):
        action = torch.where(obs[..., :1] > 0, torch.full_like(obs, off), torch.zeros_like(obs))
        return action, torch.zeros(*obs.shape[:-1], 1)

    return TensorDictModule(
        act, in_keys=["observation"], out_keys=[keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY]
    )


class TestDiscrepancyClassifier:
    @pytest.mark.parametrize("off,unsafe", [(1.0, True), (0.0, False)])
    def test_targets_are_measured_against_the_learner_after_its_fit(self, off, unsafe):
        """The rows were collected with a learner off by 1 where x[0] > 0 (as an untrained
        one is): their targets follow the learner as it is at the fit, not as it was."""
        data = batch()
        clf = DiscrepancyClassifier(make_state_learner(2), OBS_SPEC, tau=0.5)
        clf.observe(data)
        target = clf.targets(clf.store.all(), fixed_learner(off))
        torch.testing.assert_close(target, (data["observation"][:, :1] > 0).float() * unsafe)

    def test_rows_unsafe_when_collected_are_safe_once_learned(self):
        """Episode 0's rows against an untrained learner were all "unsafe" for good before:
        once the learner is exact on them, the classifier lets it drive there."""
        data = batch()
        data[keys.LEARNER_ACTION] = torch.ones(len(data), 2)  # off everywhere when collected
        clf = DiscrepancyClassifier(make_state_learner(2), OBS_SPEC, tau=0.5, steps=500)
        clf.observe(data)
        out = clf.fit(None, fixed_learner(0.0))
        assert out["classifier_unsafe_share"] == 0.0
        assert (clf.probability(data) < 0.5).all()

    def test_only_queried_rows_are_kept(self):
        clf = DiscrepancyClassifier(make_state_learner(2), OBS_SPEC)
        clf.observe(batch(queried=False))
        assert len(clf.store) == 0 and clf.fit(None, None) == {}

    def test_held_out_rows_are_kept_and_scored_apart(self):
        data = batch()
        data[keys.MIX_HELD_OUT] = data["observation"][:, :1] > 0
        clf = DiscrepancyClassifier(make_state_learner(2), OBS_SPEC, tau=0.5)
        clf.observe(data)
        out = clf.fit(None, fixed_learner(1.0))
        assert len(clf.store) == len(data)
        assert out["classifier_unsafe_share_held_out"] == 1.0  # all of them x[0] > 0
        assert 0.3 < out["classifier_unsafe_share"] < 0.7

    @pytest.mark.parametrize("holdout", [0.0, 0.3])
    def test_hold_out_draws_the_share_from_its_own_generator(self, holdout):
        clf = DiscrepancyClassifier(make_state_learner(2), OBS_SPEC, seed=5, holdout=holdout)
        rng = torch.get_rng_state()
        mask = clf.hold_out((4096, 1), torch.device("cpu"))
        assert torch.equal(torch.get_rng_state(), rng)
        assert abs(float(mask.float().mean()) - holdout) < 0.03
        again = DiscrepancyClassifier(make_state_learner(2), OBS_SPEC, seed=5, holdout=holdout)
        assert torch.equal(again.hold_out((4096, 1), torch.device("cpu")), mask)

    def test_learns_where_the_learner_is_off(self):
        clf = DiscrepancyClassifier(fixed_learner(1.0), OBS_SPEC, tau=0.5, steps=1000, seed=1)
        clf.observe(batch(1024))
        out = clf.fit(None, fixed_learner(1.0))
        assert out["classifier_accuracy"] > 0.9
        test = batch(512, seed=7)
        predicted = clf.probability(test) > 0.5
        truth = test["observation"][:, :1] > 0
        assert (predicted == truth).float().mean() > 0.9

    def test_state_round_trips(self):
        learner = make_state_learner(2)
        clf = DiscrepancyClassifier(learner, OBS_SPEC, seed=1)
        clf.observe(batch())
        clf.fit(None, learner)
        clone = DiscrepancyClassifier(learner, OBS_SPEC, seed=2)
        clone.load_state_dict(clf.state_dict())
        test = batch(seed=3)
        assert torch.equal(clone.probability(test), clf.probability(test))
        assert len(clone.store) == len(clf.store)
        assert torch.equal(clone.generator.get_state(), clf.generator.get_state())

    @pytest.mark.parametrize(
        "kwargs,match",
        [
            ({"tau": 0.0}, "tau"),
            ({"tau": -1.0}, "tau"),
            ({"holdout": 1.0}, "holdout"),
            ({"holdout": -0.1}, "holdout"),
            ({"steps": 0}, "steps"),
        ],
    )
    def test_bad_arguments_are_named(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            DiscrepancyClassifier(make_state_learner(2), OBS_SPEC, **kwargs)


def set_classifier(policy, probability: float) -> None:
    """Makes the classifier output ``probability`` everywhere (zero weights, a bias)."""
    net = policy.classifier.net
    with torch.no_grad():
        for p in net.parameters():
            p.zero_()
        net[-1].bias.fill_(math.log(probability / (1 - probability)))


class TestSafeDAgger:
    @pytest.mark.parametrize("probability,source", [(0.9, 0), (0.1, 1)])
    def test_the_classifier_decides(self, probability, source):
        policy = SafeDAggerPolicy(teacher(), make_state_learner(2), observation_spec=OBS_SPEC)
        set_classifier(policy, probability)
        td = policy(TensorDict({"observation": torch.randn(8, 2)}, [8]))
        assert td[keys.MIX_SOURCE].flatten().tolist() == [source] * 8
        assert td[keys.TEACHER_QUERIED].flatten().tolist() == [source == 0] * 8

    @pytest.mark.parametrize("episode,share", [(0, 0.3), (1, 0.0)])
    def test_holds_out_a_share_of_the_demonstrations(self, episode, share):
        from torchrl_upms.trainers.aggregation import AggregatedDataset

        policy = SafeDAggerPolicy(
            teacher(), make_state_learner(2), observation_spec=OBS_SPEC, teacher_first_episode=True
        )
        policy.set_episode(episode)
        td = policy(TensorDict({"observation": torch.randn(4096, 2)}, [4096]))
        held = td[keys.MIX_HELD_OUT]
        assert abs(float(held.float().mean()) - share) < 0.03
        dataset = AggregatedDataset(["observation"], 4096)
        added = dataset.extend(td, episode)  # the label rule keeps them out of the dataset
        assert added == int((td[keys.TEACHER_QUERIED] & ~held).sum())
        policy.classifier.observe(td)  # ... and the classifier keeps them all
        assert len(policy.classifier.store) == int(td[keys.TEACHER_QUERIED].sum())

    def test_needs_the_observation_spec(self):
        with pytest.raises(ValueError, match="observation_spec"):
            SafeDAggerPolicy(teacher(), make_state_learner(2))


class TestLazyDAgger:
    def make(self, **kwargs):
        kwargs.setdefault("noise_std", 0.0)
        return LazyDAggerPolicy(
            teacher(),
            make_state_learner(2),
            observation_spec=OBS_SPEC,
            action_spec=ACTION_SPEC,
            **kwargs,
        )

    def step(self, policy, held):
        held = torch.tensor(held).reshape(-1, 1)
        obs = torch.randn(len(held), 2, generator=torch.Generator().manual_seed(0))
        return policy(TensorDict({"observation": obs, keys.TEACHER_IN_CONTROL: held}, [len(held)]))

    @staticmethod
    def gap(out):
        return ((out[keys.LEARNER_ACTION] - out[keys.TEACHER_ACTION]) ** 2).sum(-1).detach()

    @pytest.mark.parametrize("probability,source", [(0.6, 0), (0.2, 1)])
    def test_the_classifier_calls_the_teacher_in(self, probability, source):
        policy = self.make()
        set_classifier(policy, probability)
        policy.classifier.tau = 1e-6  # no gap is below the release level: no hand-back
        out = self.step(policy, [False, False])
        assert out[keys.MIX_SOURCE].flatten().tolist() == [source, source]
        assert out["next", keys.TEACHER_IN_CONTROL].flatten().tolist() == [source == 0] * 2

    @pytest.mark.parametrize("probability", [0.01, 0.99])
    def test_a_driving_teacher_keeps_control_whatever_the_classifier_says(self, probability):
        policy = self.make()
        set_classifier(policy, probability)
        policy.classifier.tau = 1e-6
        out = self.step(policy, [True, True])
        assert out[keys.MIX_SOURCE].flatten().tolist() == [0, 0]
        assert out["next", keys.TEACHER_IN_CONTROL].all()

    @pytest.mark.parametrize("tau_auto", [0.25, 1.0])
    def test_hands_back_on_the_measured_gap(self, tau_auto):
        """The old rule handed back on c(s) < beta_r: here c(s) says "unsafe" everywhere, and
        the teacher still hands back where its action is within the release level."""
        policy = self.make(tau_auto=tau_auto)
        set_classifier(policy, 0.99)
        first = self.step(policy, [True] * 64)
        level = float(self.gap(first).median())  # about half the rows below it
        policy.classifier.tau = math.sqrt(level / tau_auto)
        out = self.step(policy, [True] * 64)
        released = self.gap(out) < level
        assert 0 < int(released.sum()) < 64
        assert (out[keys.MIX_SOURCE] == 0).all()  # the release step is the teacher's
        assert out[keys.TEACHER_QUERIED].all()  # and labelled
        assert torch.equal(out["next", keys.TEACHER_IN_CONTROL].flatten(), ~released)

    def test_switch_in_and_release_on_the_same_state(self):
        policy = self.make()
        set_classifier(policy, 0.99)
        policy.classifier.tau = 1e3
        out = self.step(policy, [False])
        assert out[keys.MIX_SOURCE].item() == 0 and not out["next", keys.TEACHER_IN_CONTROL]

    def test_noise_on_the_executed_action_only(self):
        torch.manual_seed(0)
        policy = self.make(noise_std=2.0)
        set_classifier(policy, 0.9)
        policy.classifier.tau = 1e-6
        td = self.step(policy, [False] * 64)
        assert torch.equal(td[keys.TEACHER_ACTION], torch.full((64, 2), 0.5))  # the label: clean
        assert not torch.equal(td[keys.ACTION], td[keys.TEACHER_ACTION])
        assert td[keys.ACTION].abs().max() <= 1.0  # clipped to the spec

    def test_the_release_step_runs_the_clean_action(self):
        torch.manual_seed(0)
        policy = self.make(noise_std=2.0)
        policy.classifier.tau = 1e3  # every row hands back
        td = self.step(policy, [True] * 8)
        assert torch.equal(td[keys.ACTION], td[keys.TEACHER_ACTION])

    def test_needs_the_teacher_state(self):
        policy = self.make()
        with pytest.raises(KeyError, match="in_control"):
            policy(TensorDict({"observation": torch.randn(2, 2)}, [2]))

    @pytest.mark.parametrize(
        "kwargs,match",
        [({"beta_h": 1.5}, "beta_h"), ({"beta_h": -0.1}, "beta_h"), ({"tau_auto": 0}, "tau_auto")],
    )
    def test_bad_thresholds_are_named(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            self.make(**kwargs)


class TestThriftyDAgger:
    def test_the_critic_learns_the_risk(self):
        learner = make_state_learner(2)
        critic = SafetyCritic(learner, OBS_SPEC, 2, epochs=30, seed=0)
        critic.observe(batch(1024))
        out = critic.fit(None, learner)
        assert out["critic_unsafe_transitions"] > 0
        test = batch(512, seed=5)
        risk = critic.risk(test, test[keys.ACTION]).flatten()
        unsafe = test["next", keys.OUT_OF_BOUNDS].flatten()
        assert risk[unsafe].mean() > 0.7 > 0.3 > risk[~unsafe].mean()

    def fitted(self, alpha_h, *robot_batches, seed=3):
        """A critic fitted on ``batch()``'s labels, having seen ``robot_batches``."""
        from torchrl_upms.trainers.aggregation import AggregatedDataset

        torch.manual_seed(0)
        learner = make_state_learner(2)
        critic = SafetyCritic(learner, OBS_SPEC, 2, alpha_h=alpha_h, seed=seed)
        dataset = AggregatedDataset(["observation"], 512)
        dataset.extend(batch(), 0)
        for rows in robot_batches:
            critic.observe(rows)
        return critic, learner, dataset

    @staticmethod
    def robot_batch(n, seed, held=False, shift=2.0):
        """States the learner drove (the teacher not in control), shifted off the labels."""
        rows = batch(n, seed=seed, source=keys.SOURCE_LEARNER)
        rows["observation"] = rows["observation"] + shift
        rows[keys.TEACHER_IN_CONTROL] = torch.full((n, 1), held)
        return rows

    @torch.no_grad()
    def novelty_and_risk(self, critic, learner, states):
        with torch.random.fork_rng():
            torch.manual_seed(3)
            out = learner(states.select("observation"))
        risk = critic.risk(states, out[keys.LEARNER_ACTION])
        return out[keys.LEARNER_UNCERTAINTY].flatten(), risk.flatten()

    @pytest.mark.parametrize("alpha_h", [0.1, 0.3])
    def test_switch_levels_are_quantiles_of_the_robot_states(self, alpha_h):
        """The old levels came from the aggregated (teacher-driven) states: here from the
        states the robot drove, so alpha_h is the share of them that would call in."""
        robot = self.robot_batch(512, seed=1)
        critic, learner, dataset = self.fitted(alpha_h, robot, self.robot_batch(64, 2, held=True))
        out = critic.fit(dataset, learner)
        assert out["threshold_states"] == 512  # the teacher-held rows are not the robot's
        novelty, risk = self.novelty_and_risk(critic, learner, robot)
        assert abs(float((novelty > critic.delta_h).float().mean()) - alpha_h) < 0.01
        assert abs(float((risk > critic.beta_h).float().mean()) - alpha_h) < 0.01
        assert float(critic.beta_r) == pytest.approx(float(risk.quantile(0.5)), abs=1e-6)
        aggregated, _ = self.novelty_and_risk(critic, learner, dataset.all())
        assert float(critic.delta_h) != pytest.approx(float(aggregated.quantile(1 - alpha_h)))

    def test_before_the_robot_drove_the_aggregated_states(self):
        critic, learner, dataset = self.fitted(0.1)
        assert critic.fit(dataset, learner)["threshold_states"] == 0
        novelty, risk = self.novelty_and_risk(critic, learner, dataset.all())
        assert float(critic.delta_h) == pytest.approx(float(novelty.quantile(0.9)), abs=1e-6)
        assert float(critic.beta_r) == pytest.approx(float(risk.quantile(0.5)), abs=1e-6)

    def test_few_robot_states_keep_the_levels(self):
        critic, learner, dataset = self.fitted(0.1, self.robot_batch(512, seed=1))
        critic.fit(dataset, learner)
        levels = [float(critic.delta_h), float(critic.beta_h), float(critic.beta_r)]
        critic.observe(self.robot_batch(25, seed=4, shift=-3.0))  # not more than 25
        assert critic.fit(dataset, learner)["threshold_states"] == 512
        assert [float(critic.delta_h), float(critic.beta_h), float(critic.beta_r)] == levels

    def test_the_teacher_only_episode_has_no_robot_states(self):
        policy = ThriftyDAggerPolicy(
            teacher(),
            make_state_learner(2),
            observation_spec=OBS_SPEC,
            action_spec=ACTION_SPEC,
            teacher_first_episode=True,
        )
        policy.set_episode(0)
        policy.critic.observe(self.robot_batch(64, seed=1))
        assert len(policy.critic.robot) == 0
        policy.set_episode(1)
        policy.critic.observe(self.robot_batch(64, seed=1))
        assert len(policy.critic.robot) == 64

    def test_hand_back_needs_agreement_and_low_risk(self):
        policy = ThriftyDAggerPolicy(
            teacher(), make_state_learner(2), observation_spec=OBS_SPEC, action_spec=ACTION_SPEC
        )
        critic = policy.critic
        critic.delta_h.fill_(float("inf"))  # novelty never calls
        critic.beta_h.fill_(2.0)
        critic.beta_r.fill_(2.0)  # risk always low enough
        critic.delta_r.fill_(1e-6)  # ... but the learner never agrees closely enough
        held = torch.tensor([[True], [False]])
        td = TensorDict({"observation": torch.randn(2, 2), keys.TEACHER_IN_CONTROL: held}, [2])
        out = policy(td.clone())
        assert out[keys.MIX_SOURCE].flatten().tolist() == [0, 1]
        assert out["next", keys.TEACHER_IN_CONTROL].flatten().tolist() == [True, False]
        critic.delta_r.fill_(100.0)
        out = policy(td.clone())
        assert out["next", keys.TEACHER_IN_CONTROL].flatten().tolist() == [False, False]
        critic.beta_r.fill_(0.0)  # agreement alone does not hand back: the risk is too high
        assert policy(td.clone())["next", keys.TEACHER_IN_CONTROL].flatten().tolist() == [
            True,
            False,
        ]

    def test_the_hand_back_step_is_the_teachers_and_keeps_its_label(self):
        """The old rule asked the teacher, then let the learner act, and the "acting" label
        rule dropped the label paid for: the teacher's action runs and is aggregated now."""
        from torchrl_upms.trainers.aggregation import AggregatedDataset

        policy = ThriftyDAggerPolicy(
            teacher(), make_state_learner(2), observation_spec=OBS_SPEC, action_spec=ACTION_SPEC
        )
        critic = policy.critic
        critic.delta_h.fill_(float("inf"))
        critic.beta_h.fill_(2.0)
        critic.beta_r.fill_(2.0)
        critic.delta_r.fill_(100.0)  # every held row hands back
        held = torch.ones(8, 1, dtype=torch.bool)
        td = TensorDict({"observation": torch.randn(8, 2), keys.TEACHER_IN_CONTROL: held}, [8])
        out = policy(td)
        assert (out[keys.MIX_SOURCE] == 0).all() and out[keys.TEACHER_QUERIED].all()
        assert torch.equal(out[keys.ACTION], out[keys.TEACHER_ACTION])
        assert not out["next", keys.TEACHER_IN_CONTROL].any()
        dataset = AggregatedDataset(
            ["observation"], 64, label_rule=make_algorithm("thrifty-dagger").labels
        )
        assert dataset.extend(out, 1) == 8

    def test_a_call_in_is_tested_for_release_on_the_same_state(self):
        policy = ThriftyDAggerPolicy(
            teacher(), make_state_learner(2), observation_spec=OBS_SPEC, action_spec=ACTION_SPEC
        )
        critic = policy.critic
        critic.delta_h.fill_(0.0)  # novelty calls everywhere
        critic.beta_h.fill_(2.0)
        critic.beta_r.fill_(2.0)
        critic.delta_r.fill_(100.0)
        td = TensorDict(
            {"observation": torch.randn(4, 2), keys.TEACHER_IN_CONTROL: torch.zeros(4, 1) > 0}, [4]
        )
        out = policy(td)
        assert (out[keys.MIX_SOURCE] == 0).all()
        assert not out["next", keys.TEACHER_IN_CONTROL].any()

    def test_needs_the_action_spec(self):
        with pytest.raises(ValueError, match="action_spec"):
            ThriftyDAggerPolicy(teacher(), make_state_learner(2), observation_spec=OBS_SPEC)


class TestCalibration:
    @pytest.mark.parametrize("quantile", [0.5, 0.9])
    def test_k_and_eps_from_the_learner_driven_states(self, quantile):
        torch.manual_seed(0)
        learner = make_state_learner(2)
        calibration = UncertaintyCalibration(learner, quantile=quantile, seed=4)
        calibration.observe(batch(512, source=keys.SOURCE_LEARNER))
        calibration.observe(batch(512, seed=1, source=keys.SOURCE_TEACHER))  # not kept
        assert len(calibration.store) == 512
        out = calibration.fit(None, learner)
        assert out["k"] * out["u_half"] == pytest.approx(HALF)
        with torch.random.fork_rng():
            torch.manual_seed(4)
            u = learner(calibration.store.all().select("observation"))[keys.LEARNER_UNCERTAINTY]
        alpha = 1 - torch.tanh(out["k"] * u)
        assert float((alpha <= out["eps"]).float().mean()) == pytest.approx(1 - quantile, abs=0.01)

    def test_the_impossible_rows_go_to_the_teacher(self):
        torch.manual_seed(0)
        policy = CalibratedRationalMixPolicy(teacher(), make_state_learner(2), quantile=0.75)
        policy.calibration.observe(batch(1024, source=keys.SOURCE_LEARNER))
        policy.calibration.fit(None, policy.learner)
        policy.set_episode(1)  # the rule takes the fitted k and eps when an episode starts
        td = policy(TensorDict({"observation": torch.rand(4096, 2) - 1}, [4096]))  # T absent
        assert not td[keys.MIX_ALPHA_TEACHER].any()
        share = float(td[keys.MIX_IMPOSSIBLE].float().mean())
        assert 0.15 < share < 0.35  # about 1 - q of the learner's states
        assert torch.equal(td[keys.MIX_SOURCE] == 0, td[keys.MIX_IMPOSSIBLE])

    def test_falls_back_to_the_aggregated_states(self):
        from torchrl_upms.trainers.aggregation import AggregatedDataset

        learner = make_state_learner(2)
        dataset = AggregatedDataset(["observation"], 512)
        dataset.extend(batch(), 0)
        out = UncertaintyCalibration(learner).fit(dataset, learner)
        assert out["k"] > 0 and 0 < out["eps"] < 1

    @pytest.mark.parametrize("quantile", [0.0, 1.0, -0.2])
    def test_bad_quantile_is_named(self, quantile):
        with pytest.raises(ValueError, match="quantile"):
            UncertaintyCalibration(make_state_learner(2), quantile=quantile)


class TestGradedTeacher:
    def test_values(self):
        u = graded_uncertainty(torch.tensor([0.0, 0.25, 0.5, 1.0, 3.0]), scale=0.1)
        torch.testing.assert_close(u, torch.tensor([math.inf, 0.3, 0.1, 0.0, 0.0]))

    @pytest.mark.parametrize("bad", [float("nan"), -1.0])
    def test_bad_ratio_is_named(self, bad):
        with pytest.raises(ValueError, match="gate ratio"):
            graded_uncertainty(torch.tensor([bad]), 0.1)

    def test_lane_ratio_is_the_deviation_in_gate_units(self):
        env = LaneFollowingEnv("udem1", num_envs=4, obs="state", seed=0)
        td = env.reset()
        lane_teacher = PurePursuitTeacher(env.map)
        torch.testing.assert_close(
            lane_teacher.gate_ratio(td), lane_teacher.deviation(td) / lane_teacher.threshold
        )

    def test_graded_rule_weighs_an_absent_teacher(self):
        torch.manual_seed(0)
        policy = CalibratedRationalMixPolicy(teacher(), make_state_learner(2), graded=True)
        obs = torch.tensor([[0.9, 0.0], [0.1, 0.0]])  # near the gate, far from it
        td = policy(TensorDict({"observation": obs}, [2]))
        alpha_t = td[keys.MIX_ALPHA_TEACHER].flatten()
        assert alpha_t[0] > alpha_t[1] > 0

    def test_graded_needs_a_gate_ratio(self):
        plain = GatedTeacher(lambda td: td["observation"], lambda td: td["observation"] > 0)
        with pytest.raises(ValueError, match="gate_ratio"):
            CalibratedRationalMixPolicy(plain, make_state_learner(2), graded=True)


# A small classifier budget keeps these runs short (the default is LazyDAgger's 2500 steps).
QUICK = {"safe-dagger": {"classifier_steps": 100}, "lazy-dagger": {"classifier_steps": 100}}


def lane_trainer(tmp_path, name, episodes=3, checkpoint=True, **kwargs):
    torch.manual_seed(0)
    env = TransformedEnv(
        LaneFollowingEnv("udem1", num_envs=2, obs="state", seed=0), teacher_state_primer()
    )
    return InteractiveTrainer(
        env,
        PurePursuitTeacher(env.base_env.map),
        make_state_learner(STATE_DIM),
        make_algorithm(name, **QUICK.get(name, {})),
        episodes=episodes,
        horizon=64,
        epochs=2,
        log_dir=tmp_path / "logs",
        checkpoint_dir=tmp_path / "ckpt" if checkpoint else None,
        progress=False,
        **kwargs,
    )


MODEL_METRIC = {
    "safe-dagger": "classifier_accuracy",
    "lazy-dagger": "classifier_accuracy",
    "thrifty-dagger": "beta_h",
    "upms-cal": "k",
    "upms-cal-graded": "k",
    "upms-conformal": "conformal_q",
    "upms-conformal-rs": "conformal_q",
    "upms-risk": "beta_h",
}


class TestThroughTheTrainer:
    @pytest.mark.parametrize("name", EXTENDED_ORDER)
    def test_which_rules_own_a_model(self, tmp_path, name):
        t = lane_trainer(tmp_path, name, checkpoint=False)
        assert bool(episode_models(t.policy)) == (name in MODEL_METRIC)  # sticky rules: none
        t.close()

    @pytest.mark.parametrize("name", rule_params(sorted(MODEL_METRIC)))
    def test_models_are_fitted_every_episode(self, tmp_path, name):
        t = lane_trainer(tmp_path, name, checkpoint=False)
        assert episode_models(t.policy)  # each rule owns a model
        rows = t.train()
        t.close()
        assert all(MODEL_METRIC[name] in r for r in rows)
        assert rows[0]["interventions"] == 128  # episode 0: the teacher's
        if name in ("safe-dagger", "lazy-dagger"):  # a share held out of the dataset
            assert 64 < rows[0]["rows_added"] < 128
            assert rows[0]["classifier_unsafe_share_held_out"] >= 0

    @pytest.mark.parametrize(
        "name", rule_params(["safe-dagger", "thrifty-dagger", "upms-cal", "upms-conformal"])
    )
    def test_resume_equals_uninterrupted(self, tmp_path, name):
        full = lane_trainer(tmp_path / "full", name, episodes=4, checkpoint=False)
        expected = full.train()
        full.close()
        first = lane_trainer(tmp_path / "cut", name, episodes=2)
        first.train()
        first.close()
        resumed = lane_trainer(tmp_path / "cut", name, episodes=4)
        got = resumed.train(resume=True)
        resumed.close()
        for a, b in zip(expected, got, strict=True):
            for key in ("interventions", "safety_violations", "dataset_size", MODEL_METRIC[name]):
                assert a[key] == b[key], (a["episode"], key)
        for model, again in zip(full.models.values(), resumed.models.values(), strict=True):
            for p, q in zip(model.state_dict().values(), again.state_dict().values(), strict=True):
                if isinstance(p, torch.Tensor):
                    assert torch.equal(p, q)
            assert len(model.store) == len(again.store)  # no kept row lost

    def test_models_leave_the_global_rng_alone(self, tmp_path):
        """A rule's model is initialised off the global RNG: the run around it draws the
        same numbers as without it."""
        lane_trainer(tmp_path / "a", "upms-ne", checkpoint=False)
        without = torch.get_rng_state()
        lane_trainer(tmp_path / "b", "thrifty-dagger", checkpoint=False)
        assert torch.equal(torch.get_rng_state(), without)

    def test_pendulum_without_safety_keys(self, tmp_path):
        torch.manual_seed(0)
        t = InteractiveTrainer(
            make_pendulum_env(),
            make_pendulum_teacher(sticky=True),
            make_state_learner(3, action_dim=1),
            "thrifty-dagger",
            episodes=2,
            horizon=50,
            epochs=1,
            log_dir=tmp_path,
            progress=False,
        )
        rows = t.train()
        t.close()
        assert rows[1]["critic_unsafe_transitions"] == 0.0  # no "out_of_bounds": Q -> 1

    def test_make_algorithm_overrides_the_knobs(self):
        assert make_algorithm("safe-dagger", tau=0.3).params["tau"] == 0.3
        assert make_algorithm("upms-cal", quantile=0.8).params["quantile"] == 0.8
        with pytest.raises(ValueError, match="observation_spec"):
            make_algorithm("safe-dagger", observation_spec=None)
