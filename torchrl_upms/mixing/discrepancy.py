"""DiscrepancyClassifier: SafeDAgger's safety classifier ``c(s) = P(||a_L(s) - a*(s)|| > tau)``.

It keeps every state where the teacher's action is known (where it was queried), with that
action, and after every episode, once the learner has trained, measures each kept state's
target against the learner *as it is now*: ``1[||a_L(s) - a*(s)|| > tau]``, then refits from
its last weights. The classifier reads the learner's features
(:func:`~torchrl_upms.mixing.episode_models.learner_features`).

Facts of the references (read for facts): SafeDAgger (Zhang & Cho, AAAI 2017, Alg. 2) fits
its safety policy against the primary policy just trained, on a held-out teacher set
``D_safe`` joined with the aggregated data; LazyDAgger's code (ryanhoque/thriftydagger at
5f4aec2, ``thrifty/algos/lazydagger.py``) holds 30% of the demonstrations out of the
learner's data and fits the classifier on all of them (lines 138-145), its targets measured
against the current learner (lines 153-158), after the learner's fit and again after every
retraining (lines 224-232, 308-317). A share of the demonstrations the learner never trained
on is what tells the classifier how far off the learner is on new states; on the rest it
learns where the learner is off on its own data. :class:`~torchrl_upms.mixing.safe_dagger.
SafeDAggerPolicy` marks that share (``("mix", "held_out")``, kept out of the learner's
dataset by the label rule); the rows carry the mark here too. Where we differ: LazyDAgger's
code never adds the online labels to the classifier's set (line 267 stores them for the
learner only); we keep them, as SafeDAgger's ``D_safe`` joined with the aggregated data.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Composite, Unbounded
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> learner = make_state_learner(3)
    >>> spec = Composite(observation=Unbounded(shape=(3,)))
    >>> clf = DiscrepancyClassifier(learner, spec, tau=0.1, steps=100)  # 100 Adam steps a fit
    >>> batch = TensorDict({
    ...     "observation": torch.randn(64, 3),
    ...     ("teacher", "queried"): torch.ones(64, 1, dtype=torch.bool),
    ...     ("teacher", "action"): torch.full((64, 2), 5.0),  # far from any learner's action
    ... }, [64])
    >>> clf.observe(batch)
    >>> out = clf.fit(None, learner)
    >>> out["classifier_unsafe_share"]
    1.0
    >>> bool((clf.probability(batch) > 0.5).all())
    True
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from torchrl_upms import keys
from torchrl_upms.mixing._shared import chunked
from torchrl_upms.mixing.episode_models import (
    EpisodeModel,
    feature_size,
    learner_features,
    module_device,
    small_mlp,
)
from torchrl_upms.modules.discrete_actions import action_distance

EXPERT = "expert"  # the teacher's action, in the classifier's rows
HELD_OUT = "held_out"  # bool: the learner never trained on the row


class DiscrepancyClassifier(EpisodeModel):
    """Predicts whether the learner's action is more than ``tau`` from the teacher's.

    Args:
        learner: the learner whose features the classifier reads (and whose ``in_keys`` it
            stores).
        observation_spec: the env's unbatched observation spec (sizes the input layer).
        tau: the discrepancy threshold, in action units (Euclidean norm).
        hidden: the classifier's hidden widths.
        steps, batch_size, lr: its training after every episode: ``steps`` Adam steps on
            minibatches drawn with replacement, from its last weights (LazyDAgger's code:
            500 steps per epoch, 5 epochs, batches of 100, lines 98-99 and 224-227; it
            re-creates the net for every refit, lines 308-317, with more steps each time).
        seed: its initial weights, shuffles, the learner's MC draws when the targets are
            measured, and the draws of :meth:`hold_out` (the run's global RNG is left alone).
        max_rows: states kept (None: all).
        holdout: the share of the demonstrations :meth:`hold_out` reserves, in ``[0, 1)``.
    """

    _learner: TensorDictModuleBase

    def __init__(
        self,
        learner: TensorDictModuleBase,
        observation_spec,
        *,
        tau: float = 0.1,
        hidden: tuple[int, ...] = (64, 64),
        steps: int = 2500,
        batch_size: int = 100,
        lr: float = 1e-3,
        seed: int = 0,
        max_rows: int | None = None,
        holdout: float = 0.0,
    ) -> None:
        super().__init__(max_rows)
        if not tau > 0:
            raise ValueError(f"tau must be > 0 (a discrepancy norm), got {tau!r}.")
        if not 0.0 <= holdout < 1.0:
            raise ValueError(
                f"holdout (a share of the demonstrations) must be in [0, 1), got {holdout!r}."
            )
        self.holdout = float(holdout)
        self.holdout_generator = torch.Generator().manual_seed(seed + 1)
        if not (steps >= 1 and batch_size >= 1):
            raise ValueError(f"steps and batch_size must be >= 1, got {steps!r}, {batch_size!r}.")
        self.tau, self.steps, self.batch_size = float(tau), int(steps), int(batch_size)
        self.seed = int(seed)
        self.in_keys = list(learner.in_keys)
        self.net = small_mlp(feature_size(learner, observation_spec), hidden, 1, seed)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.__dict__["_learner"] = learner  # read, not owned (no second copy in state_dict)

    def hold_out(self, shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
        """Bool ``shape``: the demonstration rows kept for the classifier alone, each with
        probability :attr:`holdout` (drawn from its own generator)."""
        if self.holdout == 0:
            return torch.zeros(shape, dtype=torch.bool, device=device)
        draws = torch.rand(shape, generator=self.holdout_generator)
        return (draws < self.holdout).to(device)

    def observe(self, batch: TensorDictBase) -> None:
        flat = batch.reshape(-1)
        asked = flat.get(keys.TEACHER_QUERIED).reshape(-1)
        if not bool(asked.any()):
            return
        rows = flat.select(*self.in_keys)[asked]
        rows.set(EXPERT, flat.get(keys.TEACHER_ACTION)[asked])
        held_out = flat.get(keys.MIX_HELD_OUT, None)
        if held_out is None:
            held_out = torch.zeros(len(flat), 1, dtype=torch.bool, device=asked.device)
        rows.set(HELD_OUT, held_out.reshape(-1, 1)[asked].bool())
        self.store.add(rows)

    def logits(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``[*B, 1]`` logits of "unsafe"."""
        return self.net(learner_features(self._learner, tensordict))

    @torch.no_grad()
    def probability(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``c(s)``, ``[*B, 1]``: the probability the learner is more than ``tau`` off."""
        return torch.sigmoid(self.logits(tensordict))

    @torch.no_grad()
    def targets(self, rows: TensorDictBase, learner) -> torch.Tensor:
        """``1[||a_L(s) - a*(s)|| > tau]``, ``[N, 1]`` float, against ``learner`` as it acts
        (its MC draws from :attr:`seed`)."""
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            actions = chunked(
                lambda r: learner(r.select(*self.in_keys)).get(keys.LEARNER_ACTION), rows
            )
        discrete = getattr(learner, "discrete", None)  # a discrete action: 1 where they differ
        gap = action_distance(actions, rows.get(EXPERT), discrete, 1)
        return (gap > self.tau).float()

    def fit(self, dataset, learner) -> dict[str, float]:
        rows = self.store.all()
        if rows is None:
            return {}
        rows = rows.to(module_device(self.net))  # kept on the CPU, fitted where the net is
        features = chunked(lambda r: learner_features(learner, r), rows)
        target = self.targets(rows, learner)
        loss_fn = nn.BCEWithLogitsLoss()
        draws = torch.randint(len(rows), (self.steps, self.batch_size), generator=self.generator)
        total = torch.zeros((), device=features.device)
        for idx in draws.to(features.device):
            loss = loss_fn(self.net(features[idx]), target[idx])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
            total += loss.detach()
        with torch.no_grad():
            predicted = torch.sigmoid(self.net(features)) > 0.5
        out = {
            "classifier_loss": float(total) / self.steps,
            "classifier_unsafe_share": float(target.mean()),
            "classifier_accuracy": float((predicted == target.bool()).float().mean()),
        }
        held_out = rows.get(HELD_OUT).reshape(-1)
        if bool(held_out.any()):
            out["classifier_unsafe_share_held_out"] = float(target[held_out].mean())
        return out
