"""MC dropout and ensemble estimators."""

import pickle

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_upms import EnsembleUncertainty, MCDropoutUncertainty, keys
from torchrl_upms.modules.mc_dropout import deterministic_prefix
from torchrl_upms.modules.models import (
    make_camera_learner,
    make_ensemble_learner,
    make_state_learner,
)
from torchrl_upms.modules.reinitialise import reinitialise


def mlp(p: float, n_in: int = 4, n_out: int = 2) -> nn.Module:
    return nn.Sequential(
        nn.Linear(n_in, 64),
        nn.ReLU(),
        nn.Dropout(p),
        nn.Linear(64, 64),
        nn.ReLU(),
        nn.Dropout(p),
        nn.Linear(64, n_out),
    )


def obs_td(n: int = 16, n_in: int = 4, batch=None) -> TensorDict:
    batch = batch or (n,)
    return TensorDict({"observation": torch.randn(*batch, n_in)}, batch)


class TestMCDropout:
    def test_zero_variance_without_dropout(self):
        td = MCDropoutUncertainty(mlp(0.0), require_dropout=False)(obs_td())
        assert td[keys.LEARNER_UNCERTAINTY].abs().max() < 1e-10

    @pytest.mark.parametrize("p", [0.1, 0.5])
    def test_positive_variance_with_dropout(self, p):
        td = MCDropoutUncertainty(mlp(p))(obs_td())
        assert (td[keys.LEARNER_UNCERTAINTY] > 0).all()
        assert (td[keys.LEARNER_VARIANCE] > 0).all()

    @pytest.mark.parametrize("reduction", ["mean", "max", "sum"])
    def test_reduction(self, reduction):
        td = MCDropoutUncertainty(mlp(0.2), reduction=reduction)(obs_td())
        var = td[keys.LEARNER_VARIANCE]
        expected = {
            "mean": var.mean(-1, True),
            "max": var.amax(-1, True),
            "sum": var.sum(-1, True),
        }[reduction]
        torch.testing.assert_close(td[keys.LEARNER_UNCERTAINTY], expected)

    @pytest.mark.parametrize("batch", [(5,), (2, 3)])
    def test_shapes_over_batch(self, batch):
        td = MCDropoutUncertainty(mlp(0.1), 7)(obs_td(batch=batch))
        assert td[keys.LEARNER_ACTION].shape == (*batch, 2)
        assert td[keys.LEARNER_VARIANCE].shape == (*batch, 2)
        assert td[keys.LEARNER_UNCERTAINTY].shape == (*batch, 1)

    def test_batched_equal_in_distribution_to_loop(self):
        """Means and variances of the batched estimator match a Python loop's, statistically."""
        net = mlp(0.3)
        learner = MCDropoutUncertainty(net, 25)
        x = torch.randn(1, 4).expand(4000, 4)  # one state, many independent estimates
        td = learner(TensorDict({"observation": x}, [4000]))
        batched_mean, batched_u = td[keys.LEARNER_ACTION], td[keys.LEARNER_UNCERTAINTY]
        with torch.no_grad():
            loop = torch.stack([net(x) for _ in range(25)])  # the reference: 25 passes
        loop_mean = loop.mean(0)
        loop_u = loop.var(0, correction=0).mean(-1, keepdim=True)
        for a, b in [(batched_mean, loop_mean), (batched_u, loop_u)]:
            se = (a.std(0) ** 2 / 4000 + b.std(0) ** 2 / 4000).sqrt()
            assert ((a.mean(0) - b.mean(0)).abs() < 5 * se + 1e-6).all()
            assert ((a.std(0) / b.std(0)) - 1).abs().max() < 0.1

    def test_samples_are_independent_per_row(self):
        learner = MCDropoutUncertainty(mlp(0.5), 10)
        x = torch.randn(1, 4).expand(2, 4)
        s = learner.samples(TensorDict({"observation": x}, [2]))
        assert not torch.equal(s[:, 0], s[:, 1])

    def test_eval_is_deterministic(self):
        learner = MCDropoutUncertainty(mlp(0.5))
        learner.eval()
        td = obs_td()
        a = learner(td.clone())
        b = learner(td.clone())
        assert torch.equal(a[keys.LEARNER_ACTION], b[keys.LEARNER_ACTION])
        assert (a[keys.LEARNER_UNCERTAINTY] == 0).all()

    def test_trunk_runs_once(self):
        calls = []

        class Trunk(nn.Module):
            def forward(self, x):
                calls.append(x.shape[0])
                return torch.tanh(x)

        learner = MCDropoutUncertainty(mlp(0.2), 25, trunk=Trunk())
        td = learner(obs_td(8))
        assert calls == [8]
        assert (td[keys.LEARNER_UNCERTAINTY] > 0).all()

    def test_custom_keys_and_prefix(self):
        learner = MCDropoutUncertainty(
            mlp(0.1, n_in=3), 4, in_keys=[("agent", "obs")], prefix="student"
        )
        td = TensorDict({("agent", "obs"): torch.randn(3, 3)}, [3])
        assert ("student", "uncertainty") in learner(td).keys(True)

    def test_missing_key(self):
        with pytest.raises(KeyError, match="pixels"):
            MCDropoutUncertainty(mlp(0.1), in_keys=["pixels"])(obs_td())

    @pytest.mark.parametrize(
        "kwargs,match",
        [({"num_samples": 0}, "num_samples"), ({"reduction": "median"}, "reduction")],
    )
    def test_bad_arguments(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            MCDropoutUncertainty(mlp(0.1), **kwargs)


def reference_samples(learner: MCDropoutUncertainty, td: TensorDict) -> torch.Tensor:
    """The plain MC samples: the whole module on the expanded batch, in one forward."""
    x = td.get("observation").reshape(-1, td.get("observation").shape[-1])
    s = learner.num_samples
    out = learner.module(x.expand(s, *x.shape).reshape(-1, x.shape[-1]))
    return out.reshape(s, *td.batch_size, -1)


class TestMCDropoutFastPaths:
    """The deterministic prefix runs once per row and the expanded batch goes in chunks; the
    samples are the same values, mask for mask, as the plain expanded forward."""

    @pytest.mark.parametrize("batch", [(1,), (16,), (3, 5)])
    def test_prefix_once_per_row_is_bit_identical(self, batch):
        torch.manual_seed(0)
        learner = MCDropoutUncertainty(mlp(0.2), num_samples=25)
        td = obs_td(batch=batch)
        torch.manual_seed(1)
        fast = learner.samples(td)
        torch.manual_seed(1)
        assert torch.equal(fast, reference_samples(learner, td))

    def test_prefix_runs_on_the_rows_not_the_samples(self):
        net = mlp(0.2)
        seen = []
        net[0].register_forward_hook(lambda m, i, o: seen.append(i[0].shape[0]))
        MCDropoutUncertainty(net, num_samples=25)(obs_td(n=8))
        assert seen == [8]

    @pytest.mark.parametrize("chunk_elements", [1, 100, 64 * 7, None])
    def test_chunks_give_the_same_masks(self, chunk_elements):
        # One dropout layer after the prefix: chunking draws the masks in the same order (the
        # values equal up to the rounding of the matrix kernel a small chunk gets).
        net = nn.Sequential(nn.Linear(4, 64), nn.ReLU(), nn.Dropout(0.3), nn.Linear(64, 2))
        learner = MCDropoutUncertainty(net, num_samples=9, chunk_elements=chunk_elements)
        td = obs_td(n=13)
        torch.manual_seed(2)
        chunked = learner.samples(td)
        torch.manual_seed(2)
        reference = reference_samples(learner, td)
        torch.testing.assert_close(chunked, reference, rtol=1e-6, atol=1e-6)
        assert not torch.equal(chunked[0], chunked[1])  # independent masks per sample

    def test_no_prefix_for_a_custom_forward(self):
        class Net(nn.Sequential):
            def forward(self, x):
                return super().forward(x) * 2

        assert deterministic_prefix(Net(nn.Linear(4, 2), nn.Dropout(0.1))) == []
        assert deterministic_prefix(nn.Linear(4, 2)) == []
        with_norm = nn.Sequential(nn.Linear(4, 8), nn.BatchNorm1d(8), nn.Dropout(0.1))
        assert len(deterministic_prefix(with_norm)) == 1  # batch statistics: not row by row

    @pytest.mark.parametrize("mc", ["head", "full"])
    def test_camera_learner_matches_the_loop_in_distribution(self, mc):
        torch.manual_seed(0)
        learner = make_camera_learner(mc=mc, num_samples=200)
        pixels = torch.randint(0, 255, (2, 60, 80, 3), dtype=torch.uint8)
        with torch.no_grad():
            batched = learner.samples(TensorDict({"pixels": pixels}, [2]))
            loop = torch.stack([learner.predict(pixels) for _ in range(200)])
        assert batched.shape == loop.shape == (200, 2, 2)
        torch.testing.assert_close(batched.mean(0), loop.mean(0), atol=0.02, rtol=0.2)
        torch.testing.assert_close(batched.std(0), loop.std(0), atol=0.01, rtol=0.3)

    def test_bad_chunk_elements(self):
        with pytest.raises(ValueError, match="chunk_elements"):
            MCDropoutUncertainty(mlp(0.1), chunk_elements=0)


class TestEnsemble:
    def test_mean_and_variance_match_members(self):
        nets = [mlp(0.0) for _ in range(5)]
        learner = EnsembleUncertainty(nets)
        td = learner(obs_td())
        with torch.no_grad():
            ref = torch.stack([net(td["observation"]) for net in nets])
        torch.testing.assert_close(td[keys.LEARNER_ACTION], ref.mean(0))
        torch.testing.assert_close(td[keys.LEARNER_VARIANCE], ref.var(0, correction=0))
        assert (td[keys.LEARNER_UNCERTAINTY] > 0).all()

    def test_pickles(self):
        learner = EnsembleUncertainty([mlp(0.0) for _ in range(3)])
        clone = pickle.loads(pickle.dumps(learner))
        td = obs_td()
        torch.testing.assert_close(
            learner(td.clone())[keys.LEARNER_ACTION], clone(td.clone())[keys.LEARNER_ACTION]
        )

    def test_trains_through_parameters(self):
        learner = EnsembleUncertainty([mlp(0.0) for _ in range(3)])
        opt = torch.optim.Adam(learner.parameters(), lr=1e-2)
        x, y = torch.randn(64, 4), torch.randn(64, 2)
        first = None
        for _ in range(50):
            loss = (learner.predict(x) - y).pow(2).mean()
            first = first if first is not None else loss.item()
            opt.zero_grad()
            loss.backward()
            opt.step()
        assert loss.item() < 0.5 * first

    def test_dropout_members_differ_and_eval_is_deterministic(self):
        learner = EnsembleUncertainty([mlp(0.5) for _ in range(3)])
        td = obs_td()
        a = learner(td.clone())[keys.LEARNER_ACTION]
        b = learner(td.clone())[keys.LEARNER_ACTION]
        assert not torch.equal(a, b)
        learner.eval()
        a = learner(td.clone())[keys.LEARNER_ACTION]
        b = learner(td.clone())[keys.LEARNER_ACTION]
        assert torch.equal(a, b)

    def test_needs_two_members(self):
        with pytest.raises(ValueError, match="at least 2"):
            EnsembleUncertainty([mlp(0.0)])


class TestReinitialise:
    """A refit from scratch (``TrainerConfig.refit="scratch"``): every weight drawn anew."""

    @pytest.mark.parametrize(
        "make",
        [
            lambda: make_state_learner(5, hidden=(8, 8)),
            lambda: make_ensemble_learner(5, hidden=(8, 8), members=3),
            lambda: make_camera_learner(num_samples=2),
        ],
    )
    def test_every_parameter_changes(self, make):
        torch.manual_seed(0)
        learner = make()
        before = [p.detach().clone() for p in learner.parameters()]
        reinitialise(learner)
        after = list(learner.parameters())
        assert all(not torch.equal(a, b) for a, b in zip(before, after, strict=True))

    def test_ensemble_members_stay_distinct_and_xavier(self):
        torch.manual_seed(0)
        learner = make_ensemble_learner(64, hidden=(128,), members=4)
        reinitialise(learner)
        weights = learner.params["hidden", "0", "weight"].detach()  # [K, 128, 64]
        assert all(not torch.equal(weights[0], weights[i]) for i in range(1, 4))
        bound = (6 / (64 + 128)) ** 0.5  # Xavier-uniform's, as HACO's members
        assert float(weights.abs().max()) <= bound and float(weights.abs().max()) > 0.9 * bound

    def test_a_parameter_no_reset_covers_is_named(self):
        net = nn.Sequential(nn.Linear(2, 2))
        net.register_parameter("scale", nn.Parameter(torch.ones(1)))
        before = net[0].weight.detach().clone()
        with pytest.raises(ValueError, match=r"\['scale'\]"):
            reinitialise(net)
        assert torch.equal(net[0].weight, before)  # nothing reset

    @pytest.mark.parametrize("members", [1, 0])
    def test_too_few_members(self, members):
        with pytest.raises(ValueError, match="members"):
            make_ensemble_learner(3, members=members)
