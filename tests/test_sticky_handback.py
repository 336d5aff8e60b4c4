"""The sticky handback of the UPMS family: a teacher in control keeps it while its gate holds
(or while U_L stays above the release level), where the paper's rule draws every step afresh;
checked on hand-made rows and through a real collector on the lane env."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_upms import keys
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.mixing import RationalMixPolicy
from torchrl_upms.modules.explorers import make_explorer
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.algorithms import make_algorithm

N = 400


class Gated(TensorDictModule):
    """A teacher attending everywhere (U_T = 0) whose gate holds where ``obs[0] > 0``."""

    def __init__(self):
        super().__init__(
            lambda obs: (torch.zeros(*obs.shape[:-1], 2), torch.zeros(*obs.shape[:-1], 1)),
            in_keys=["observation"],
            out_keys=[keys.TEACHER_ACTION, keys.TEACHER_UNCERTAINTY],
        )

    def gate(self, tensordict):
        return tensordict["observation"][..., :1] > 0


def learner(u: float):
    return TensorDictModule(
        lambda obs: (torch.ones(*obs.shape[:-1], 2), torch.full((*obs.shape[:-1], 1), u)),
        in_keys=["observation"],
        out_keys=[keys.LEARNER_ACTION, keys.LEARNER_UNCERTAINTY],
    )


def rows(gate: bool, in_control: bool) -> TensorDict:
    obs = torch.full((N, 3), 1.0 if gate else -1.0)
    control = torch.full((N, 1), in_control)
    return TensorDict({"observation": obs, keys.TEACHER_IN_CONTROL: control}, [N])


class TestStickyRule:
    @pytest.mark.parametrize("handback", ["sample", "sticky"])
    def test_the_teacher_in_control_keeps_it_while_its_gate_holds(self, handback):
        torch.manual_seed(0)
        policy = RationalMixPolicy(Gated(), learner(0.0), handback=handback)
        source = policy(rows(gate=True, in_control=True))["mix", "source"]
        teacher_share = float((source == 0).float().mean())
        if handback == "sticky":
            assert teacher_share == 1.0
        else:  # alpha_T = alpha_L = 1: the paper's draw hands back about half the rows
            assert 0.4 < teacher_share < 0.6

    @pytest.mark.parametrize("in_control", [True, False])
    def test_no_hold_without_the_gate_or_control(self, in_control):
        torch.manual_seed(0)
        policy = RationalMixPolicy(Gated(), learner(0.0), handback="sticky")
        gate = not in_control  # in control with the gate released, or the gate on but not held
        source = policy(rows(gate=gate, in_control=in_control))["mix", "source"]
        assert 0.4 < float((source == 0).float().mean()) < 0.6  # the paper's draw

    @pytest.mark.parametrize("u_l,held", [(0.5, True), (0.01, False)])
    def test_release_level_on_the_learners_uncertainty(self, u_l, held):
        torch.manual_seed(0)
        policy = RationalMixPolicy(Gated(), learner(u_l), handback="sticky", release=0.1)
        source = policy(rows(gate=False, in_control=True))["mix", "source"]
        share = float((source == 0).float().mean())
        assert (share == 1.0) if held else share < 1.0

    def test_held_rows_never_go_to_the_explorer(self):
        torch.manual_seed(0)
        spec = make_env("lane", "udem1", num_envs=1, obs="state").action_spec
        policy = RationalMixPolicy(
            Gated(),
            learner(0.5),
            handback="sticky",
            release=0.1,
            explore_weight="confidence",
            explorer=make_explorer("uniform", spec),
        )
        td = rows(gate=False, in_control=True)
        td["teacher", "uncertainty"] = torch.full((N, 1), float("inf"))
        assert bool((policy(td)["mix", "source"] == 0).all())

    def test_bad_settings_are_named(self):
        with pytest.raises(ValueError, match="handback='late' is not one of"):
            RationalMixPolicy(Gated(), learner(0.0), handback="late")
        with pytest.raises(ValueError, match="give handback='sticky'"):
            RationalMixPolicy(Gated(), learner(0.0), release=0.1)
        with pytest.raises(ValueError, match="release"):
            RationalMixPolicy(Gated(), learner(0.0), handback="sticky", release=float("nan"))
        policy = RationalMixPolicy(Gated(), learner(0.0), handback="sticky")
        with pytest.raises(KeyError, match="with_teacher_state"):
            policy(TensorDict({"observation": torch.ones(2, 3)}, [2]))


class TestThroughTheCollector:
    @pytest.mark.parametrize("algorithm", ["upms-ne-sticky", "upms-sticky"])
    def test_no_handback_while_the_gate_holds(self, algorithm):
        torch.manual_seed(0)
        env = make_env("lane", "udem1", num_envs=8, obs="state", seed=0)
        teacher = make_teacher("lane", "udem1")
        explorer = make_explorer("uniform", env.action_spec)
        policy = make_algorithm(algorithm).make_policy(teacher, make_state_learner(7), explorer)
        collector = InteractiveCollector(env, policy, horizon=128)
        try:
            (batch,) = list(collector.episode(1))  # an untrained learner drifts: gates open
        finally:
            collector.shutdown()
        source = batch["mix", "source"].squeeze(-1)
        gate = teacher.gate(batch).squeeze(-1)
        drove = source[:, :-1] == 0
        kept = drove & gate[:, 1:]  # drove step t, the gate holds at step t + 1
        assert int(kept.sum()) > 20  # the protocol put the teacher in control
        assert bool((source[:, 1:][kept] == 0).all())
