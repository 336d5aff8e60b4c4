"""RationalMixPolicy dropped into plain TorchRL collectors on Pendulum-v1."""

import pytest
import torch
from torch import nn
from torchrl.collectors import Collector, MultiSyncCollector

from torchrl_upms import MCDropoutUncertainty, RationalMixPolicy, UniformExplorer, keys
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher

MIX_KEYS = [
    keys.MIX_ALPHA_TEACHER,
    keys.MIX_ALPHA_LEARNER,
    keys.MIX_P_TEACHER,
    keys.MIX_SOURCE,
    keys.MIX_IMPOSSIBLE,
    keys.TEACHER_QUERIED,
    keys.TEACHER_ACTION,
    keys.TEACHER_UNCERTAINTY,
    keys.LEARNER_ACTION,
    keys.LEARNER_UNCERTAINTY,
    keys.ACTION,
]


def make_policy(explore: bool) -> RationalMixPolicy:
    env = make_pendulum_env()
    net = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Dropout(0.1), nn.Linear(64, 1))
    explorer = UniformExplorer(env.action_spec) if explore else None
    # With a binary (0 / inf) teacher, w = p_chosen never hands control to the explorer (see
    # RationalMixPolicy); w = alpha of the chosen component does, where the learner is unsure.
    return RationalMixPolicy(
        make_pendulum_teacher(sticky=True),
        MCDropoutUncertainty(net, 25),
        explorer=explorer,
        explore_weight="confidence",
        action_spec=env.action_spec,
    )


def check_batch(batch, explore: bool) -> None:
    present = batch.keys(True, True)
    for key in MIX_KEYS:
        assert key in present, key
    source = batch[keys.MIX_SOURCE]
    alpha_t, alpha_l = batch[keys.MIX_ALPHA_TEACHER], batch[keys.MIX_ALPHA_LEARNER]
    p = batch[keys.MIX_P_TEACHER]
    possible = ~batch[keys.MIX_IMPOSSIBLE]
    torch.testing.assert_close(p[possible], (alpha_t / (alpha_t + alpha_l))[possible])
    # The executed action is the chosen source's.
    is_t = source == keys.SOURCE_TEACHER
    is_l = source == keys.SOURCE_LEARNER
    assert torch.equal(batch[keys.ACTION][is_t], batch[keys.TEACHER_ACTION][is_t])
    assert torch.equal(batch[keys.ACTION][is_l], batch[keys.LEARNER_ACTION][is_l])
    assert batch[keys.TEACHER_QUERIED][is_t].all()
    # The teacher's state is carried: it was in control at t iff it acted at t-1 (same traj).
    same_traj = ~batch["next", "done"][..., :-1, :]
    prev_t = is_t[..., :-1, :]
    now_in_control = batch[keys.TEACHER_IN_CONTROL][..., 1:, :]
    assert torch.equal(now_in_control[same_traj], prev_t[same_traj])
    assert is_t.any() and is_l.any()
    if explore:
        assert (source == keys.SOURCE_EXPLORER).any()
    else:
        assert not (source == keys.SOURCE_EXPLORER).any()


def collect(collector) -> list:
    try:
        return list(collector)
    finally:
        collector.shutdown()


class TestCollectors:
    @pytest.mark.parametrize("explore", [False, True])
    def test_collector(self, explore):
        collector = Collector(
            make_pendulum_env,
            make_policy(explore),
            frames_per_batch=400,
            total_frames=800,
            auto_register_policy_transforms=False,
        )
        batches = collect(collector)
        assert len(batches) == 2
        for batch in batches:
            check_batch(batch, explore)

    @pytest.mark.e2e
    @pytest.mark.timeout(240)
    def test_multisync_two_workers(self):
        envs = [make_pendulum_env, make_pendulum_env]
        collector = MultiSyncCollector(
            envs,
            make_policy(explore=True),
            frames_per_batch=400,
            total_frames=800,
            auto_register_policy_transforms=False,
        )
        batches = collect(collector)
        assert len(batches) == 2
        for batch in batches:
            assert batch.batch_size == (2, 200)
            check_batch(batch, explore=True)
