"""GatedTeacher, the teacher-state primer, and the explorers."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from torchrl_upms import (
    GatedTeacher,
    GaussianExplorer,
    UniformExplorer,
    keys,
    teacher_state_primer,
)
from torchrl_upms.envs.lane.teacher import AuthorsLaneExplorer
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher


def gate_td(attend, in_control=None):
    n = len(attend)
    td = TensorDict({"x": torch.tensor(attend, dtype=torch.float32).unsqueeze(-1)}, [n])
    if in_control is not None:
        td[keys.TEACHER_IN_CONTROL] = torch.tensor(in_control).unsqueeze(-1)
    return td


def make_gated(sticky):
    return GatedTeacher(
        lambda td: 2 * td["x"], lambda td: td["x"] > 0.5, sticky=sticky, in_keys=["x"]
    )


class TestGatedTeacher:
    def test_non_sticky(self):
        td = make_gated(False).uncertainty_step(gate_td([1, 0, 1]))
        assert td[keys.TEACHER_UNCERTAINTY].flatten().tolist() == [0.0, math.inf, 0.0]

    @pytest.mark.parametrize(
        "in_control,expected",
        [
            ([False, False, True], [0.0, math.inf, 0.0]),
            ([True, True, False], [0.0, 0.0, math.inf]),
        ],
    )
    def test_sticky_keeps_attending_while_in_control(self, in_control, expected):
        td = make_gated(True).uncertainty_step(gate_td([1, 0, 0], in_control))
        assert td[keys.TEACHER_UNCERTAINTY].flatten().tolist() == expected

    def test_sticky_without_primer_says_what_to_do(self):
        with pytest.raises(KeyError, match="teacher_state_primer"):
            make_gated(True).uncertainty_step(gate_td([1]))

    def test_forward_runs_both_steps(self):
        td = make_gated(False)(gate_td([1, 0]))
        assert td[keys.TEACHER_ACTION].flatten().tolist() == [2.0, 0.0]

    def test_primer_resets_to_false(self):
        env = make_pendulum_env()
        assert env.reset()[keys.TEACHER_IN_CONTROL].dtype == torch.bool
        assert not env.reset()[keys.TEACHER_IN_CONTROL].any()
        assert keys.TEACHER_IN_CONTROL in teacher_state_primer().primers.keys(True)

    def test_pendulum_teacher_swings_up_and_holds(self):
        env = make_pendulum_env()
        teacher = make_pendulum_teacher()
        for seed in range(3):
            env.set_seed(seed)

            def policy(td):
                td["action"] = teacher.act(td)
                return td

            rollout = env.rollout(200, policy)
            obs = rollout["next", "observation"]
            theta = torch.atan2(obs[:, 1], obs[:, 0])
            assert theta[-50:].abs().max() < 0.05, seed


class TestExplorers:
    def test_uniform_within_spec_batched_spec(self):
        spec = Bounded(-torch.ones(4, 2), torch.ones(4, 2) * 0.5, shape=(4, 2))  # batched
        out = UniformExplorer(spec)(TensorDict({}, [1000]))[keys.EXPLORER_ACTION]
        assert out.shape == (1000, 2)
        assert (out >= -1).all() and (out <= 0.5).all()
        assert out.std(0).min() > 0.3

    @pytest.mark.parametrize("sigma", [0.0, 0.2])
    def test_gaussian_around_learner(self, sigma):
        spec = Bounded(-1.0, 1.0, shape=(2,))
        base = torch.tensor([0.0, 0.9]).expand(5000, 2)
        td = TensorDict({keys.LEARNER_ACTION: base}, [5000])
        out = GaussianExplorer(spec, sigma)(td)[keys.EXPLORER_ACTION]
        assert out.max() <= 1.0  # clipped to the spec
        if sigma == 0:
            assert torch.equal(out, base)
        else:
            assert abs(out[:, 0].std().item() - sigma) < 0.02
            assert abs(out[:, 0].mean().item()) < 0.02
            assert (out[:, 1] == 1.0).float().mean() > 0.25  # ~31% clipped

    def test_authors_lane_explorer(self):
        a = AuthorsLaneExplorer()(TensorDict({}, [20000]))[keys.EXPLORER_ACTION]
        frac_full_left = (a[:, 1] == 1.0).float().mean().item()
        assert abs(frac_full_left - (1 - 1 / math.pi)) < 0.02
        assert a[:, 0].min() >= 0 and a[:, 0].max() <= 1

    def test_bad_sigma(self):
        with pytest.raises(ValueError, match="sigma"):
            GaussianExplorer(Bounded(-1.0, 1.0, shape=(1,)), -1.0)
