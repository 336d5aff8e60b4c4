"""The algorithm registry, each baseline's rule, and the label rules."""

import math

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded

from torchrl_upms import UniformExplorer, keys
from torchrl_upms.mixing import (
    AggreVaTePolicy,
    BetaMixPolicy,
    DropoutDAggerPolicy,
    EnsembleDAggerPolicy,
    RationalMixPolicy,
    TakeoverPolicy,
)
from torchrl_upms.modules.teachers import GatedTeacher, TeacherBase
from torchrl_upms.trainers.aggregation import AggregatedDataset, LabelRule
from torchrl_upms.trainers.algorithms import REGISTRY, TABLE_ORDER, algorithm_names, make_algorithm

PAPER = list(TABLE_ORDER)


class Teacher(TeacherBase):
    """Lazy teacher: U from ("in", "u"), action +1; counts the rows it is asked on."""

    in_keys = [("in", "u")]

    def __init__(self):
        super().__init__()
        self.asked = 0

    def uncertainty_step(self, td):
        td.set(keys.TEACHER_UNCERTAINTY, td.get(("in", "u")))
        return td

    def action_step(self, td):
        self.asked += td.numel()
        td.set(keys.TEACHER_ACTION, torch.ones(*td.batch_size, 2))
        return td


class Learner(TensorDictModuleBase):
    """Writes action -1 (or ("in", "a")), uncertainty and per-dim variance from the input."""

    in_keys = [("in", "var")]
    out_keys = [keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY, keys.LEARNER_VARIANCE]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        var = td.get(("in", "var"))
        action = td.get(("in", "a"), None)
        td.set(keys.LEARNER_ACTION, -torch.ones_like(var) if action is None else action)
        td.set(keys.LEARNER_VARIANCE, var)
        td.set(keys.LEARNER_UNCERTAINTY, var.mean(-1, keepdim=True))
        return td


def make_td(n, u=0.0, var=0.0, action=None):
    td = TensorDict(
        {("in", "u"): torch.full((n, 1), float(u)), ("in", "var"): torch.full((n, 2), float(var))},
        [n],
    )
    if action is not None:
        td[("in", "a")] = action
    return td


EXPLORER = UniformExplorer(Bounded(-0.5, 0.5, shape=(2,)))


class TestRegistry:
    def test_every_paper_algorithm_is_registered(self):
        paper = "supervised dagger aggrevate dropout-dagger ensemble-dagger hg-dagger upms"
        assert set(PAPER) == set(paper.split()) | {"upms-ne", "upms-sl", "upms-ne-sl"}
        assert set(PAPER) <= set(algorithm_names())

    def test_unknown_name_lists_the_known_ones(self):
        with pytest.raises(ValueError, match="Unknown algorithm 'dagr'.*dagger.*upms-ne-sl"):
            make_algorithm("dagr")

    def test_unknown_override_lists_the_parameters(self):
        with pytest.raises(ValueError, match=r"\['beta'\].*'p'"):
            make_algorithm("dagger", beta=0.5)

    @pytest.mark.parametrize("name", PAPER)
    def test_builds_a_policy(self, name):
        algo = make_algorithm(name)
        policy = algo.make_policy(Teacher(), Learner(), EXPLORER)
        assert (policy.explorer is not None) == algo.explorer
        policy.set_episode(3, horizon=8)
        td = policy(make_td(5))
        assert td[keys.MIX_SOURCE].shape == (5, 1)

    def test_label_overrides(self):
        assert make_algorithm("upms", self_label=True).labels.self_label
        algo = make_algorithm("dagger", label_every_step=True)
        assert algo.params["query"] == "every"
        policy = algo.make_policy(Teacher(), Learner())
        policy.set_episode(5)
        td = policy(make_td(50))
        assert td[keys.TEACHER_QUERIED].all()

    @pytest.mark.parametrize(
        "name,self_label,explorer",
        [
            ("upms", False, True),
            ("upms-ne", False, False),
            ("upms-sl", True, True),
            ("upms-ne-sl", True, False),
        ],
    )
    def test_upms_variants(self, name, self_label, explorer):
        algo = REGISTRY[name]
        policy = algo.make_policy(Teacher(), Learner(), explorer=EXPLORER)
        assert algo.policy_cls is RationalMixPolicy and policy.k == 30.0  # the paper's k
        assert algo.labels.self_label == self_label and algo.explorer == explorer


class TestRules:
    def test_first_episode_is_the_teachers(self):
        for name in PAPER:
            policy = make_algorithm(name).make_policy(Teacher(), Learner(), EXPLORER)
            policy.set_episode(0, horizon=8)
            td = policy(make_td(20, u=math.inf))
            assert (td[keys.MIX_SOURCE] == 0).all() and td[keys.TEACHER_QUERIED].all(), name

    @pytest.mark.parametrize("p", [0.99, 0.9, 0.5])
    def test_dagger_beta_schedule(self, p):
        policy = BetaMixPolicy(Teacher(), Learner(), p=p)
        n = 100_000
        for episode in [1, 2, 5, 9]:
            policy.set_episode(episode)
            beta = p ** (episode - 1)
            assert policy.beta == pytest.approx(beta)
            td = policy(make_td(n))
            freq = (td[keys.MIX_SOURCE] == 0).float().mean().item()
            assert abs(freq - beta) <= 4 * math.sqrt(beta * (1 - beta) / n) + 1e-9
            assert torch.equal(td[keys.TEACHER_QUERIED], td[keys.MIX_SOURCE] == 0)

    def test_aggrevate_switch(self):
        teacher = Teacher()
        policy = AggreVaTePolicy(teacher, Learner(), explorer=EXPLORER, p=0.5)
        horizon, n = 20, 64
        policy.set_episode(3, horizon)
        sources = torch.stack(
            [policy(make_td(n))[keys.MIX_SOURCE][:, 0] for _ in range(horizon)], 1
        )  # [n, T]
        explored = (sources == 2).sum(1)
        assert (explored == 1).all()  # exactly one explorer step per env
        t = (sources == 2).float().argmax(1)
        for i in range(n):
            assert (sources[i, int(t[i]) + 1 :] == 0).all()  # the teacher after t
        assert len(set(t.tolist())) > 5  # t drawn per env
        policy.set_episode(4, horizon)  # a new episode draws new switch times
        assert policy._t is None

    def test_dropout_dagger_threshold(self):
        policy = DropoutDAggerPolicy(Teacher(), Learner(), threshold=0.1)
        policy.set_episode(2)
        td = make_td(3)
        td[("in", "var")] = torch.tensor([[0.05, 0.2], [0.05, 0.05], [0.11, 0.0]])
        out = policy(td)
        assert out[keys.MIX_SOURCE].flatten().tolist() == [0, 1, 0]

    def test_ensemble_dagger_queries_everywhere(self):
        teacher = Teacher()
        policy = EnsembleDAggerPolicy(teacher, Learner(), tau=0.1, chi=0.01)
        policy.set_episode(2)
        action = torch.tensor([[1.0, 1.0], [1.0, 0.95], [0.0, 0.0], [1.0, 1.0]])
        td = make_td(4, action=action)
        td[("in", "var")] = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.5, 0.5]])
        out = policy(td)
        # Near the teacher and certain -> learner; far or uncertain -> teacher.
        assert out[keys.MIX_SOURCE].flatten().tolist() == [1, 1, 0, 0]
        assert out[keys.TEACHER_QUERIED].all() and teacher.asked == 4

    def test_hg_dagger_takeover(self):
        policy = TakeoverPolicy(Teacher(), Learner())
        policy.set_episode(1)
        td = make_td(2)
        td[("in", "u")] = torch.tensor([[0.0], [math.inf]])
        out = policy(td)
        assert out[keys.MIX_SOURCE].flatten().tolist() == [0, 1]
        assert out[keys.TEACHER_QUERIED].flatten().tolist() == [True, False]

    def test_hg_dagger_hands_control_back(self):
        # A sticky gated teacher attends while in control; the takeover follows its gate, so
        # the teacher releases control where the gate no longer fires.
        teacher = GatedTeacher(
            lambda td: torch.ones(*td.batch_size, 2),
            lambda td: td["x"] > 0.5,
            sticky=True,
            in_keys=["x"],
        )
        policy = TakeoverPolicy(teacher, Learner())
        policy.set_episode(1)
        td = make_td(3)
        td["x"] = torch.tensor([[1.0], [0.0], [0.0]])
        td[keys.TEACHER_IN_CONTROL] = torch.tensor([[True], [True], [False]])
        out = policy(td)
        assert out[keys.TEACHER_UNCERTAINTY].flatten().tolist() == [0.0, 0.0, math.inf]
        assert out[keys.MIX_SOURCE].flatten().tolist() == [0, 1, 1]


def labelled_batch():
    """Rows: teacher acted+queried, learner+attentive teacher, learner alone, explorer."""
    return TensorDict(
        {
            "observation": torch.arange(4.0).unsqueeze(-1),
            keys.TEACHER_QUERIED: torch.tensor([[True], [True], [False], [False]]),
            keys.MIX_SOURCE: torch.tensor([[0], [1], [1], [2]]),
            keys.TEACHER_ACTION: torch.tensor([[1.0, 1.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]),
            keys.LEARNER_ACTION: torch.full((4, 2), -1.0),
        },
        [4],
    )


class TestLabelRules:
    @pytest.mark.parametrize(
        "rule,obs,labels,sources",
        [
            (LabelRule(), [0, 1], [1, 1], [0, 0]),
            (LabelRule(self_label=True), [0, 1, 2], [1, 1, -1], [0, 0, 1]),
            (LabelRule(teacher="acting"), [0], [1], [0]),
            (LabelRule(teacher="acting", self_label=True), [0, 2], [1, -1], [0, 1]),
        ],
    )
    def test_rows_and_labels(self, rule, obs, labels, sources):
        data = AggregatedDataset(["observation"], 10, label_rule=rule)
        assert data.extend(labelled_batch(), episode=3) == len(obs)
        rows = data.all()
        assert rows["observation"].flatten().tolist() == obs
        assert rows[keys.LABEL][:, 0].tolist() == labels
        assert rows[keys.LABEL_SOURCE].flatten().tolist() == sources
        assert (rows[keys.EPISODE] == 3).all()

    def test_self_labels_only_where_no_teacher_label(self):
        data = AggregatedDataset(["observation"], 10, label_rule=LabelRule(self_label=True))
        data.extend(labelled_batch(), episode=0)
        rows = data.all()
        self_rows = rows[keys.LABEL_SOURCE].flatten() == 1
        # Row 1 had both an attentive teacher and the learner in control: teacher label only.
        assert rows["observation"][self_rows].flatten().tolist() == [2.0]

    def test_full_dataset_refuses_to_overwrite(self):
        data = AggregatedDataset(["observation"], 3)
        data.extend(labelled_batch(), episode=0)
        with pytest.raises(RuntimeError, match="full"):
            data.extend(labelled_batch(), episode=1)

    def test_memmap_and_dump_roundtrip(self, tmp_path):
        data = AggregatedDataset(
            ["observation"],
            10,
            storage="memmap",
            scratch_dir=tmp_path / "mm",
            label_rule=LabelRule(self_label=True),
        )
        data.extend(labelled_batch(), episode=0)
        data.dump(tmp_path / "ckpt")
        other = AggregatedDataset(["observation"], 10, label_rule=LabelRule(self_label=True))
        other.load(tmp_path / "ckpt")
        assert torch.equal(other.all()["observation"], data.all()["observation"])
        assert torch.equal(other.generator.get_state(), data.generator.get_state())

    def test_epoch_visits_every_row_once(self):
        data = AggregatedDataset(["observation"], 100, label_rule=LabelRule(self_label=True))
        for _ in range(10):
            data.extend(labelled_batch(), episode=0)
        seen = torch.cat([b["observation"] for b in data.epochs(1, 7)])
        assert len(seen) == 30 and sorted(seen.flatten().tolist()) == sorted(
            data.all()["observation"].flatten().tolist()
        )

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="teacher='always'"):
            LabelRule(teacher="always")
        with pytest.raises(ValueError, match="storage='disk'"):
            AggregatedDataset(["observation"], 10, storage="disk")
