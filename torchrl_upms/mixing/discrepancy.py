"""DiscrepancyClassifier: SafeDAgger's safety classifier ``c(s) = P(||a_L(s) - a*(s)|| > tau)``.

Trained after every episode (an :class:`~torchrl_upms.mixing.episode_models.EpisodeModel`) on every
state where both actions are known, i.e. where the teacher was queried. The target of a state
is measured when it was collected, against the learner *of that episode*: a learner that has
not trained on the state yet. Measuring it after the learner's fit instead would ask the
learner about its own training set, where it is right by construction, and the classifier
would learn that the learner is always safe (SafeDAgger's authors trained it on held-out
data for the same reason). The classifier reads the learner's features
(:func:`~torchrl_upms.mixing.episode_models.learner_features`) and is refitted from its last
weights.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Composite, Unbounded
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> learner = make_state_learner(3)
    >>> spec = Composite(observation=Unbounded(shape=(3,)))
    >>> clf = DiscrepancyClassifier(learner, spec, tau=0.1)
    >>> batch = TensorDict({
    ...     "observation": torch.randn(64, 3),
    ...     ("teacher", "queried"): torch.ones(64, 1, dtype=torch.bool),
    ...     ("teacher", "action"): torch.ones(64, 2),
    ...     ("learner", "action"): torch.zeros(64, 2),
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
from torch import nn

from torchrl_upms import keys
from torchrl_upms.mixing.episode_models import (
    EpisodeModel,
    feature_size,
    learner_features,
    minibatches,
    module_device,
    small_mlp,
)

UNSAFE: str = "unsafe"  # the classifier's target key in its rows


class DiscrepancyClassifier(EpisodeModel):
    """Predicts whether the learner's action is more than ``tau`` from the teacher's.

    Args:
        learner: the learner whose features the classifier reads (and whose ``in_keys`` it
            stores).
        observation_spec: the env's unbatched observation spec (sizes the input layer).
        tau: the discrepancy threshold, in action units (Euclidean norm).
        hidden: the classifier's hidden widths.
        epochs, batch_size, lr: its training after every episode (Adam).
        seed: its initial weights and shuffles (the run's global RNG is left alone).
        max_rows: states kept (None: all).
    """

    def __init__(
        self,
        learner: nn.Module,
        observation_spec,
        *,
        tau: float = 0.1,
        hidden: tuple[int, ...] = (64, 64),
        epochs: int = 10,
        batch_size: int = 64,
        lr: float = 1e-3,
        seed: int = 0,
        max_rows: int | None = None,
    ) -> None:
        super().__init__(max_rows)
        if not tau > 0:
            raise ValueError(f"tau must be > 0 (a discrepancy norm), got {tau!r}.")
        self.tau, self.epochs, self.batch_size = float(tau), int(epochs), int(batch_size)
        self.in_keys = list(learner.in_keys)
        self.net = small_mlp(feature_size(learner, observation_spec), hidden, 1, seed)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.__dict__["_learner"] = learner  # read, not owned (no second copy in state_dict)

    def observe(self, batch: TensorDictBase) -> None:
        flat = batch.reshape(-1)
        asked = flat.get(keys.TEACHER_QUERIED).reshape(-1)
        if not bool(asked.any()):
            return
        rows = flat.select(*self.in_keys, keys.LEARNER_ACTION, keys.TEACHER_ACTION)[asked]
        gap = (rows.get(keys.LEARNER_ACTION) - rows.get(keys.TEACHER_ACTION)).norm(dim=-1)
        kept = rows.select(*self.in_keys)
        kept.set(UNSAFE, (gap > self.tau).float().unsqueeze(-1))
        self.store.add(kept)

    def logits(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``[*B, 1]`` logits of "unsafe"."""
        return self.net(learner_features(self._learner, tensordict))

    @torch.no_grad()
    def probability(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``c(s)``, ``[*B, 1]``: the probability the learner is more than ``tau`` off."""
        return torch.sigmoid(self.logits(tensordict))

    def fit(self, dataset, learner) -> dict[str, float]:
        rows = self.store.all()
        if rows is None:
            return {}
        rows = rows.to(module_device(self.net))  # kept on the CPU, fitted where the net is
        features = learner_features(learner, rows)
        target = rows.get(UNSAFE)
        loss_fn = nn.BCEWithLogitsLoss()
        total = 0.0
        for _ in range(self.epochs):
            for idx in minibatches(len(rows), self.batch_size, self.generator):
                loss = loss_fn(self.net(features[idx]), target[idx])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += float(loss.detach()) * len(idx)
        with torch.no_grad():
            predicted = torch.sigmoid(self.net(features)) > 0.5
        return {
            "classifier_loss": total / (self.epochs * len(rows)),
            "classifier_unsafe_share": float(target.mean()),
            "classifier_accuracy": float((predicted == target.bool()).float().mean()),
        }
