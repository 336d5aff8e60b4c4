"""Discrete action specs end to end: the encoding, the categorical learner and its
uncertainty, the checks, the loss, the labels, the explorer, the rules, episodes counted, and
the gymnasium tasks (LunarLander, CartPole) through a real collector and the recipe."""

import csv
import importlib.util
import math

import pytest
import torch
from end_to_end import rule_params
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import Bounded, Categorical, MultiOneHot, OneHot
from torchrl.envs import GymEnv
from torchrl.envs.utils import check_env_specs

from torchrl_upms import keys
from torchrl_upms.collectors.episode_returns import EpisodeReturns, running_returns
from torchrl_upms.envs.cart_pole import make_cart_pole_env, make_cart_pole_teacher
from torchrl_upms.envs.lunar_lander import (
    make_lunar_lander_env,
    make_lunar_lander_teacher,
)
from torchrl_upms.mixing import RationalMixPolicy
from torchrl_upms.modules.categorical_uncertainty import (
    CATEGORICAL_MEASURES,
    categorical_summary,
)
from torchrl_upms.modules.discrete_actions import DiscreteActions, spec_from_json
from torchrl_upms.modules.ensemble import EnsembleUncertainty
from torchrl_upms.modules.explorers import GaussianExplorer, SampledExplorer
from torchrl_upms.modules.models import make_camera_learner, make_state_learner, mlp_head
from torchrl_upms.modules.teachers import GatedTeacher, with_teacher_state
from torchrl_upms.trainers.aggregation import AggregatedDataset, LabelRule
from torchrl_upms.trainers.algorithms import algorithm_names
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.trainer import InteractiveTrainer

SPECS = {
    "one_hot": OneHot(4, dtype=torch.int64),
    "index": Categorical(4),
    "index1": Categorical(4, shape=(1,)),
}
REFUSED = ("thrifty-dagger", "upms-risk", "lazy-dagger")  # by name, on a discrete spec
# LunarLander needs Box2D (the box2d extra): those tests run where it is installed
box2d = [
    pytest.mark.box2d,
    pytest.mark.skipif(
        importlib.util.find_spec("Box2D") is None, reason="Box2D (the box2d extra) is not installed"
    ),
]


def obs(n: int = 5, dim: int = 8) -> TensorDict:
    return TensorDict({"observation": torch.randn(n, dim)}, [n])


def gated_teacher(spec, attend: bool = True) -> GatedTeacher:
    actions = DiscreteActions(spec)
    return GatedTeacher(
        lambda td: actions.encode(torch.zeros(td.batch_size, dtype=torch.long)),
        lambda td: torch.full((*td.batch_size, 1), attend),
        sticky=False,
    )


class TestEncoding:
    @pytest.mark.parametrize("name", list(SPECS))
    def test_round_trip(self, name):
        actions = DiscreteActions(SPECS[name])
        index = torch.tensor([3, 0, 2])
        encoded = actions.encode(index)
        assert encoded.dtype == SPECS[name].dtype
        assert tuple(encoded.shape) == (3, *actions.shape)
        assert actions.index(encoded, batch_ndim=1).tolist() == [3, 0, 2]
        actions.check(encoded, (3,), "x")

    @pytest.mark.parametrize(
        "name, value, message",
        [
            ("one_hot", torch.zeros(2, 4), "is a float"),
            ("one_hot", torch.tensor([[1, 1, 0, 0], [1, 0, 0, 0]]), "not a one-hot row"),
            ("one_hot", torch.tensor([[1, 0, 0]]), "expected shape"),
            ("index", torch.tensor([1, 4]), r"not an index in \[0, 4\)"),
            ("index", torch.tensor([-1, 0]), "flat row 0"),
            ("index1", torch.tensor([1, 2]), "expected shape"),
        ],
    )
    def test_refused(self, name, value, message):
        with pytest.raises(ValueError, match=message) as err:
            DiscreteActions(SPECS[name]).check(value, value.shape[:1], ("teacher", "action"))
        assert "('teacher', 'action')" in str(err.value) and "n=4" in str(err.value)

    def test_multi_refused_naming_the_spec(self):
        with pytest.raises(NotImplementedError, match="MultiOneHot"):
            DiscreteActions(MultiOneHot([2, 3]))

    @pytest.mark.parametrize("name", list(SPECS))
    def test_json(self, name):
        actions = DiscreteActions(SPECS[name])
        again = DiscreteActions(spec_from_json(actions.to_json()))
        assert (again.n, again.one_hot, again.shape, again.dtype) == (
            actions.n,
            actions.one_hot,
            actions.shape,
            actions.dtype,
        )


class TestCategoricalUncertainty:
    @pytest.mark.parametrize("measure", CATEGORICAL_MEASURES)
    @pytest.mark.parametrize("seed", [0, 1])
    def test_range(self, measure, seed):
        torch.manual_seed(seed)
        logits = torch.randn(25, 64, 4) * 3
        _, u = categorical_summary(logits, measure)
        high = 1 - 1 / 4 if measure == "variation_ratio" else math.log(4)
        assert u.shape == (64, 1) and bool((u >= 0).all()) and bool((u <= high + 1e-6).all())

    def test_agreeing_samples_have_no_mutual_information(self):
        logits = torch.randn(1, 8, 4).expand(25, 8, 4)
        probs, mi = categorical_summary(logits, "mutual_information")
        _, entropy = categorical_summary(logits, "entropy")
        assert float(mi.abs().max()) < 1e-5 and bool((entropy > 0).all())
        assert torch.allclose(probs, torch.softmax(logits[0], -1))

    def test_batched_equals_row_by_row(self):
        logits = torch.randn(25, 6, 3)
        _, batched = categorical_summary(logits, "mutual_information")
        rows = [
            categorical_summary(logits[:, i : i + 1], "mutual_information")[1] for i in range(6)
        ]
        assert torch.allclose(batched, torch.cat(rows), atol=1e-6)


class TestCategoricalLearner:
    @pytest.mark.parametrize("name", list(SPECS))
    def test_writes_the_spec_encoding(self, name):
        learner = make_state_learner(8, action_spec=SPECS[name], hidden=(16,))
        td = learner(obs())
        DiscreteActions(SPECS[name]).check(td[keys.LEARNER_ACTION], (5,), keys.LEARNER_ACTION)
        assert td[keys.LEARNER_PROBS].shape == (5, 4)
        assert td[keys.LEARNER_UNCERTAINTY].shape == (5, 1)

    def test_eval_is_greedy_and_deterministic(self):
        learner = make_state_learner(8, action_spec=SPECS["index"], hidden=(16,)).eval()
        td = obs()
        a, b = learner(td.clone())[keys.LEARNER_ACTION], learner(td.clone())[keys.LEARNER_ACTION]
        logits = learner.predict(td["observation"])
        assert torch.equal(a, b) and torch.equal(a, logits.argmax(-1))

    def test_camera_learner(self):
        learner = make_camera_learner(num_samples=3, action_spec=SPECS["one_hot"])
        pixels = torch.randint(0, 255, (2, 60, 80, 3), dtype=torch.uint8)
        td = learner(TensorDict({"pixels": pixels}, [2]))
        assert td[keys.LEARNER_ACTION].shape == (2, 4) and td[keys.LEARNER_PROBS].shape == (2, 4)

    def test_ensemble(self):
        nets = [mlp_head(8, (16,), 4, 0.0) for _ in range(3)]
        learner = EnsembleUncertainty(nets, action_spec=SPECS["index"], measure="entropy")
        td = learner(obs())
        assert td[keys.LEARNER_ACTION].dtype == torch.int64
        assert learner.predict(td["observation"]).shape == (3, 5, 4)

    def test_nan_logit_refused(self):
        learner = make_state_learner(8, action_spec=SPECS["one_hot"], hidden=(16,))
        with pytest.raises(ValueError, match=r"logits .* hold NaN .*OneHot\(n=4"):
            learner(TensorDict({"observation": torch.full((2, 8), float("nan"))}, [2]))

    def test_action_dim_contradicting_the_spec(self):
        with pytest.raises(ValueError, match="action_dim=2 contradicts"):
            make_state_learner(8, action_dim=2, action_spec=SPECS["one_hot"])


class TestFitsTheSpec:
    """A learner or teacher that does not fit the env's action spec is refused before the first
    step, naming the key and both specs."""

    @pytest.mark.parametrize(
        "learner_spec, env_spec, message",
        [
            (None, SPECS["one_hot"], "writes float actions"),
            (SPECS["one_hot"], Bounded(-1.0, 1.0, shape=(4,)), "is categorical"),
            (OneHot(3, dtype=torch.int64), SPECS["one_hot"], "n=3"),
            (SPECS["index"], SPECS["one_hot"], "Categorical"),
        ],
    )
    def test_library_learner(self, learner_spec, env_spec, message):
        kwargs = {"action_dim": 4} if learner_spec is None else {"action_spec": learner_spec}
        learner = make_state_learner(8, hidden=(16,), **kwargs)
        with pytest.raises(ValueError, match=message) as err:
            RationalMixPolicy(gated_teacher(SPECS["one_hot"]), learner, action_spec=env_spec)
        assert "('learner', 'action')" in str(err.value)

    def test_own_learner_checked_on_its_first_call(self):
        net = TensorDictModule(
            nn.Linear(8, 4), ["observation"], [keys.LEARNER_ACTION]
        )  # float logits as the action, no uncertainty module
        learner = TensorDictModule(
            lambda x: (net.module(x), torch.zeros(*x.shape[:-1], 1)),
            ["observation"],
            [keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY],
        )
        policy = RationalMixPolicy(
            gated_teacher(SPECS["one_hot"]), learner, action_spec=SPECS["one_hot"]
        )
        with pytest.raises(ValueError, match=r"is a float, but the env's action spec is OneHot"):
            policy(obs())

    @pytest.mark.parametrize("wrong", ["index", "float", "out_of_range"])
    def test_teacher_label_of_the_wrong_encoding(self, wrong):
        spec = SPECS["one_hot"]
        value = {
            "index": lambda n: torch.zeros(n, dtype=torch.long),
            "float": lambda n: torch.zeros(n, 4),
            "out_of_range": lambda n: torch.full((n, 4), 2, dtype=torch.long),
        }[wrong]
        teacher = GatedTeacher(
            lambda td: value(td.batch_size[0]),
            lambda td: torch.ones(*td.batch_size, 1, dtype=torch.bool),
            sticky=False,
        )
        learner = make_state_learner(8, action_spec=spec, hidden=(16,))
        policy = RationalMixPolicy(teacher, learner, action_spec=spec, query="every")
        with pytest.raises(ValueError, match=r"teacher.*OneHot\(n=4") as err:
            policy(obs())
        assert "('teacher', 'action')" in str(err.value)


class TestLoss:
    @pytest.mark.parametrize("name", list(SPECS))
    def test_cross_entropy(self, name):
        spec = SPECS[name]
        learner = make_state_learner(8, action_spec=spec, hidden=(16,)).eval()
        labels = DiscreteActions(spec).encode(torch.tensor([0, 1, 2, 3, 1]))
        batch = obs().set(keys.LABEL, labels)
        value = ImitationLoss(learner)(batch)["loss_imitation"]
        logits = learner.predict(batch["observation"])
        expected = nn.functional.cross_entropy(logits, torch.tensor([0, 1, 2, 3, 1]))
        assert torch.allclose(value, expected)

    def test_same_value_as_torchrl_bc_loss(self):
        """Ours on a plain categorical module equals torchrl's BCLoss(cross_entropy) on the
        same network and index labels."""
        from torchrl.objectives import BCLoss

        net, x, labels = nn.Linear(8, 4), torch.randn(5, 8), torch.tensor([0, 1, 2, 3, 1])
        actor = TensorDictModule(net, ["observation"], ["action"])
        data = TensorDict({"observation": x, "action": labels}, [5])
        theirs = BCLoss(actor, loss_function="cross_entropy")(data)["loss_bc"]

        class Plain(nn.Module):
            in_keys = ["observation"]
            discrete = DiscreteActions(SPECS["index"])

            def __init__(self):
                super().__init__()
                self.net = net

            def predict(self, x):
                return self.net(x)

        batch = TensorDict({"observation": x, keys.LABEL: labels}, [5])
        assert torch.allclose(ImitationLoss(Plain())(batch)["loss_imitation"], theirs)

    def test_ensemble_every_member(self):
        nets = [mlp_head(8, (16,), 4, 0.0) for _ in range(3)]
        learner = EnsembleUncertainty(nets, action_spec=SPECS["index"])
        batch = obs().set(keys.LABEL, torch.tensor([0, 1, 2, 3, 1]))
        assert ImitationLoss(learner)(batch)["loss_imitation"].shape == ()

    def test_integer_labels_need_a_categorical_learner(self):
        batch = obs().set(keys.LABEL, torch.tensor([0, 1, 2, 3, 1]))
        with pytest.raises(ValueError, match="not categorical"):
            ImitationLoss(make_state_learner(8, action_dim=4))(batch)


class TestLabelsAndExplorer:
    @pytest.mark.parametrize("name", list(SPECS))
    def test_labels_keep_the_encoding(self, name):
        spec = SPECS[name]
        actions = DiscreteActions(spec)
        n = 6
        batch = TensorDict(
            {
                "observation": torch.randn(n, 8),
                keys.TEACHER_ACTION: actions.encode(torch.full((n,), 2)),
                keys.LEARNER_ACTION: actions.encode(torch.full((n,), 1)),
                keys.TEACHER_QUERIED: torch.tensor([True, False] * 3).unsqueeze(-1),
                keys.MIX_SOURCE: torch.ones(n, 1, dtype=torch.long),
            },
            [n],
        )
        data = AggregatedDataset(["observation"], 16, label_rule=LabelRule(self_label=True))
        data.extend(batch, 0)
        label = data.all()[keys.LABEL]
        assert label.dtype == spec.dtype
        assert actions.index(label, 1).tolist() == [2, 1, 2, 1, 2, 1]

    def test_sampled_explorer_draws_the_spec(self):
        explorer = SampledExplorer(SPECS["one_hot"])
        probs = torch.tensor([[0.0, 0.0, 1.0, 0.0]]).expand(50, 4)
        out = explorer(TensorDict({keys.LEARNER_PROBS: probs}, [50]))[keys.EXPLORER_ACTION]
        assert bool((out.argmax(-1) == 2).all()) and out.dtype == torch.int64

    def test_gaussian_refused_on_a_discrete_spec(self):
        with pytest.raises(ValueError, match="OneHot.*'sampled'"):
            GaussianExplorer(SPECS["one_hot"])


def reference_returns(reward, done, start):
    """Row by row, step by step: the return so far of each step's episode."""
    out = torch.zeros_like(reward)
    for r in range(reward.shape[0]):
        running = float(start[r])
        for t in range(reward.shape[1]):
            running += float(reward[r, t])
            out[r, t] = running
            if done[r, t]:
                running = 0.0
    return out


class TestEpisodeReturns:
    @pytest.mark.parametrize("seed", [0, 1, 2])
    def test_running_returns_match_a_loop(self, seed):
        g = torch.Generator().manual_seed(seed)
        reward = torch.randn(4, 30, generator=g)
        done = torch.rand(4, 30, generator=g) < 0.15
        start = torch.randn(4, generator=g)
        assert torch.allclose(
            running_returns(reward, done, start), reference_returns(reward, done, start), atol=1e-5
        )

    def test_chunks_equal_one_stretch(self):
        g = torch.Generator().manual_seed(3)
        reward, done = torch.randn(3, 40, generator=g), torch.rand(3, 40, generator=g) < 0.1
        whole, parts = EpisodeReturns(), EpisodeReturns()
        whole.add(reward, done)
        for i in range(0, 40, 10):
            parts.add(reward[:, i : i + 10], done[:, i : i + 10])
        a, b = whole.result(), parts.result()
        assert a["episodes"] == b["episodes"] and a["cut_episodes"] == b["cut_episodes"]
        assert math.isclose(a["episode_return"], b["episode_return"], rel_tol=1e-5)
        assert math.isclose(a["cut_return"], b["cut_return"], rel_tol=1e-5)

    @pytest.mark.box2d
    @pytest.mark.skipif(importlib.util.find_spec("Box2D") is None, reason="needs the box2d extra")
    def test_evaluate_counts_episodes_not_the_horizon_sum(self):
        """gymnasium's heuristic on LunarLander: one episode's return, not the sum of the
        several it flies in the horizon."""
        from torchrl_upms.collectors.evaluation import evaluate

        env = make_lunar_lander_env()
        teacher = make_lunar_lander_teacher(env.action_spec, always=True)
        out = evaluate(teacher, env, horizon=1000, seed=0, action_key=keys.TEACHER_ACTION)
        assert out["eval_episodes"] >= 2 and out["eval_success_rate"] == 1.0
        assert 150 < out["eval_episode_return"] < 350 < out["eval_return"]


class TestGymnasiumTasks:
    @pytest.mark.parametrize(
        "make",
        [pytest.param(make_lunar_lander_env, marks=box2d), make_cart_pole_env],
        ids=["lander", "cart_pole"],
    )
    @pytest.mark.parametrize("encoding", [False, True], ids=["one_hot", "index"])
    def test_env_specs(self, make, encoding):
        env = make(num_envs=2, categorical_action_encoding=encoding)
        check_env_specs(env)
        assert keys.OUT_OF_BOUNDS in env.observation_spec.keys(True, True)

    @pytest.mark.parametrize("reset_seeds", ["episode", "run"])
    def test_seeded_starts(self, tmp_path, reset_seeds):
        """reset_seeds="episode": episode i of every rule starts where the env seeded with
        start_pose_seed + i starts; "run": the env is seeded once (with the run's seed)."""
        from torchrl_upms.data.record import load_record

        starts = {}
        for algorithm in ("upms-ne", "dagger"):
            spec = make_cart_pole_env().action_spec_unbatched
            learner = make_state_learner(4, action_spec=spec, hidden=(8,))
            folder = tmp_path / algorithm
            trainer = InteractiveTrainer(
                make_cart_pole_env,
                make_cart_pole_teacher(spec),
                learner,
                algorithm,
                episodes=3,
                horizon=8,
                epochs=1,
                progress=False,
                log_dir=str(tmp_path),
                checkpoint_dir=str(folder),
                reset_seeds=reset_seeds,
            )
            trainer.train()
            steps = load_record(folder / "record").steps()
            first = steps.get(keys.RECORD_STEP).reshape(-1) == 0
            starts[algorithm] = steps.get("observation")[first]
        expected = []
        for episode in range(3):
            env = make_cart_pole_env()
            env.set_seed(trainer.config.start_pose_seed + episode)
            expected.append(env.reset()["observation"])
        expected = torch.stack(expected)
        assert len(starts["dagger"]) == 3
        if reset_seeds == "episode":
            assert torch.equal(starts["upms-ne"], expected)
            assert torch.equal(starts["dagger"], expected)
        else:
            assert not torch.equal(starts["upms-ne"][1:], expected[1:])


class UnseedableCartPole(GymEnv):
    def _set_seed(self, seed):
        raise NotImplementedError("this env draws its own starts")


class TestSeeding:
    def test_an_env_that_cannot_be_seeded_says_so(self, tmp_path):
        env = with_teacher_state(UnseedableCartPole("CartPole-v1"))
        spec = env.action_spec_unbatched
        trainer = InteractiveTrainer(
            env,
            make_cart_pole_teacher(spec),
            make_state_learner(4, action_spec=spec, hidden=(8,)),
            "supervised",
            episodes=1,
            horizon=8,
            progress=False,
            log_dir=str(tmp_path),
        )
        with pytest.raises(ValueError, match="cannot be seeded.*draws its own starts"):
            trainer.train()
        trainer.close()


class TestRulesEndToEnd:
    @pytest.mark.parametrize(
        "algorithm", rule_params([a for a in algorithm_names() if a not in REFUSED])
    )
    def test_every_rule_runs_on_a_discrete_spec(self, algorithm):
        env = make_cart_pole_env(num_envs=2)
        spec = env.action_spec_unbatched
        learner = make_state_learner(4, action_spec=spec, hidden=(8,))
        trainer = InteractiveTrainer(
            env,
            make_cart_pole_teacher(spec, sticky=True),
            learner,
            algorithm,
            episodes=2,
            horizon=16,
            epochs=1,
            progress=False,
            log_dir="/tmp/upms-tests",
            explorer="sampled",
        )
        rows = trainer.train()
        assert rows[0]["interventions"] == 32 and rows[-1]["loss"] is not None

    @pytest.mark.parametrize("algorithm", REFUSED)
    def test_refused_by_name(self, algorithm):
        env = make_cart_pole_env()
        spec = env.action_spec_unbatched
        with pytest.raises(ValueError, match="cannot run on the discrete action spec"):
            InteractiveTrainer(
                env,
                make_cart_pole_teacher(spec, sticky=True),
                make_state_learner(4, action_spec=spec),
                algorithm,
                episodes=1,
                horizon=8,
                progress=False,
                log_dir="/tmp/upms-tests",
            )

    def test_both_encodings_give_the_same_counts(self):
        counts = []
        for encoding in (False, True):
            env = make_cart_pole_env(num_envs=2, categorical_action_encoding=encoding)
            spec = env.action_spec_unbatched
            torch.manual_seed(0)
            trainer = InteractiveTrainer(
                env,
                make_cart_pole_teacher(spec),
                make_state_learner(4, action_spec=spec, hidden=(8,)),
                "upms",
                episodes=2,
                horizon=16,
                epochs=1,
                progress=False,
                log_dir="/tmp/upms-tests",
                explorer="sampled",
            )
            counts.append([(r["interventions"], r["learner_steps"]) for r in trainer.train()])
        assert counts[0] == counts[1]


class TestRecipe:
    def test_cart_pole_recipe_and_its_outputs(self, tmp_path):
        from torchrl_upms.cli.main import main

        out = tmp_path / "cp"
        main(
            [
                "train",
                "cart-pole",
                "--algorithm",
                "upms-ne",
                "--episodes",
                "2",
                "--horizon",
                "50",
                "--eval-envs",
                "2",
                "--eval-horizon",
                "60",
                "--threads",
                "1",
                "--out",
                str(out),
            ]
        )
        rows = list(csv.DictReader((out / "metrics.csv").open()))
        assert rows[-1]["eval_episodes"] != "" and rows[0]["episodes"] != ""
        assert (out / "checkpoints" / "upms-ne-seed0" / "learner.pt").exists()

    def test_human_teacher_refused(self, tmp_path):
        from torchrl_upms.cli.main import main

        with pytest.raises(SystemExit) as err:
            main(["train", "cart-pole", "--teacher", "human", "--out", str(tmp_path / "x")])
        assert err.value.code == 2 and not (tmp_path / "x").exists()


class TestNothingWritten:
    """A refused learner or teacher leaves no run behind."""

    @pytest.mark.parametrize("fault", ["float_head", "teacher_index"])
    def test_refused_before_anything_is_written(self, tmp_path, fault):
        env = make_cart_pole_env()
        spec = env.action_spec_unbatched
        if fault == "float_head":
            teacher, learner = make_cart_pole_teacher(spec), make_state_learner(4, action_dim=2)
        else:  # a teacher that answers with indices on a one-hot spec
            teacher = GatedTeacher(
                lambda td: torch.zeros(td.batch_size, dtype=torch.long),
                lambda td: torch.ones(*td.batch_size, 1, dtype=torch.bool),
                sticky=False,
            )
            learner = make_state_learner(4, action_spec=spec)
        run = tmp_path / "run"
        with pytest.raises(ValueError, match=r"OneHot\(n=2"):
            trainer = InteractiveTrainer(
                env,
                teacher,
                learner,
                "supervised",
                episodes=1,
                horizon=8,
                progress=False,
                log_dir=str(tmp_path / "logs"),
                checkpoint_dir=str(run),
            )
            trainer.train()
        left = sorted(p.name for p in run.rglob("*")) if run.exists() else []
        assert not [name for name in left if name in ("config.json", "checkpoint", "learner.pt")]
        assert not (run / "record").exists() or not any((run / "record").iterdir())


class TestDemonstrations:
    """A discrete run's data back in: its labels keep the encoding; a bad label is named."""

    @pytest.mark.parametrize("name", list(SPECS))
    def test_labels_checked_in_the_spec_encoding(self, name):
        from torchrl.data import Composite, Unbounded

        from torchrl_upms.trainers.demonstration_checks import check_demonstrations

        spec, obs_spec = SPECS[name], Composite(observation=Unbounded(shape=(8,)))
        actions = DiscreteActions(spec)
        good = obs().set(keys.LABEL, actions.encode(torch.tensor([0, 1, 2, 3, 0])))
        rows = check_demonstrations(good, ["observation"], obs_spec, spec)
        assert rows[keys.LABEL].dtype == spec.dtype
        bad = good.clone()
        bad[keys.LABEL][3] = 7 if not actions.one_hot else 2  # out of range / not one-hot
        with pytest.raises(ValueError, match=r"flat row 3 .*n=4"):
            check_demonstrations(bad, ["observation"], obs_spec, spec)
        floats = good.clone().set(keys.LABEL, good[keys.LABEL].float())
        with pytest.raises(ValueError, match="float32"):
            check_demonstrations(floats, ["observation"], obs_spec, spec)

    @pytest.mark.parametrize("source", ["record", "lerobot", "minari"])
    def test_a_discrete_run_warm_starts_another(self, tmp_path, source):
        from torchrl_upms.data.demonstrations import load_demonstrations

        spec = make_cart_pole_env().action_spec_unbatched

        def trainer(folder, **kwargs):
            learner = make_state_learner(4, action_spec=spec, hidden=(8,))
            return InteractiveTrainer(
                make_cart_pole_env,
                make_cart_pole_teacher(spec),
                learner,
                "upms-ne",
                episodes=1,
                horizon=40,
                epochs=1,
                progress=False,
                log_dir=str(tmp_path),
                checkpoint_dir=str(folder),
                **kwargs,
            )

        first = trainer(tmp_path / "first")
        first.train()
        path = tmp_path / "first"
        if source == "lerobot":
            pytest.importorskip("pyarrow")
            from torchrl_upms.data.export import export

            path = tmp_path / "lerobot"
            export(tmp_path / "first", path, format="lerobot")
        if source == "minari":  # gymnasium's Discrete(n) indices, back to the one-hot spec
            pytest.importorskip("minari")
            from torchrl_upms.data.export import export

            path = tmp_path / "minari"
            export(tmp_path / "first", path, format="minari")
        demos = load_demonstrations(path, ["observation"])
        assert len(demos) == 40 and not demos[keys.LABEL].is_floating_point()
        second = trainer(tmp_path / "second", demonstrations=demos, skip_first_episode=True)
        rows = second.train()
        assert rows[0]["demonstrations"] == 40 and rows[0]["dataset_size"] == 40
