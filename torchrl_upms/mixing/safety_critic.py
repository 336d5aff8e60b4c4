"""SafetyCritic: ThriftyDAgger's ``Q(s, a)``, the probability of staying safe, and its
thresholds.

Trained after every episode by TD on every collected transition ``(s, a, s')`` with the
reward "still safe": the target is 0 where ``s'`` is out of bounds, 1 where the episode ended
safely there, else ``(1 - gamma) + gamma * Q(s', a_L(s'))`` (``a_L`` the trained learner's
deterministic action), so ``Q`` stays in ``[0, 1]`` and ``risk = 1 - Q``. Then the
thresholds are set for a target intervention rate ``alpha_h``: ``delta_h`` and ``beta_h`` are
the ``(1 - alpha_h)`` quantiles of novelty (the learner's uncertainty ``U_L``) and risk over
the aggregated states, ``delta_r`` the mean squared learner-teacher discrepancy on them, and
``beta_r = beta_h``. An env without ``"out_of_bounds"`` has no unsafe transition: the critic
then learns ``Q = 1`` and only novelty calls the teacher.

Simplified from ThriftyDAgger (stated): novelty is the learner's own uncertainty estimator
(the variance across an ensemble's members with
:class:`~torchrl_upms.modules.ensemble.EnsembleUncertainty`, as in the paper; MC-dropout variance
with the default learners); the critic reads the learner's features and the action, one
network, no target network; the switch-back risk threshold equals the switch-in one.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Composite, Unbounded
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> learner = make_state_learner(3)
    >>> critic = SafetyCritic(learner, Composite(observation=Unbounded(shape=(3,))), 2)
    >>> float(critic.beta_h), float(critic.delta_h)  # before any fit: everything is novel
    (0.0, 0.0)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn

from torchrl_upms import keys
from torchrl_upms.mixing._shared import chunked
from torchrl_upms.mixing.episode_models import (
    EpisodeModel,
    feature_size,
    learner_features,
    minibatches,
    module_device,
    small_mlp,
)

UNSAFE_NEXT = "unsafe_next"  # bool: s' is out of bounds
DONE_NEXT = "done_next"  # bool: the episode ended at s'


class SafetyCritic(EpisodeModel):
    """``Q(s, a)`` (probability of staying safe) and ThriftyDAgger's four thresholds.

    Args:
        learner: the learner (features, its action at ``s'``, its uncertainty).
        observation_spec: the env's unbatched observation spec.
        action_dim: the size of the action.
        alpha_h: the target intervention rate: the rule's knob, in ``(0, 1)``.
        gamma: the discount of "still safe".
        hidden, epochs, batch_size, lr: the critic network and its training after every episode.
        seed: its weights, shuffles and MC draws (the run's global RNG is left alone).
        max_rows: transitions kept (None: all).
    """

    def __init__(
        self,
        learner: nn.Module,
        observation_spec,
        action_dim: int,
        *,
        alpha_h: float = 0.1,
        gamma: float = 0.9,
        hidden: tuple[int, ...] = (64, 64),
        epochs: int = 10,
        batch_size: int = 64,
        lr: float = 1e-3,
        seed: int = 0,
        max_rows: int | None = None,
    ) -> None:
        super().__init__(max_rows)
        if not 0.0 < alpha_h < 1.0:
            raise ValueError(
                f"alpha_h (a target intervention rate) must be in (0, 1), got {alpha_h!r}."
            )
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma!r}.")
        self.alpha_h, self.gamma = float(alpha_h), float(gamma)
        self.epochs, self.batch_size, self.seed = int(epochs), int(batch_size), int(seed)
        self.in_keys = list(learner.in_keys)
        width = feature_size(learner, observation_spec) + action_dim
        self.net = small_mlp(width, hidden, 1, seed)
        self.optimizer = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.__dict__["_learner"] = learner
        for name in ("delta_h", "beta_h", "delta_r", "beta_r"):
            self.register_buffer(name, torch.zeros(()))

    # ------------------------------------------------------------- collected
    def observe(self, batch: TensorDictBase) -> None:
        flat = batch.reshape(-1)
        rows = flat.select(*self.in_keys, keys.ACTION)
        for key in self.in_keys:
            rows.set(keys.next_key(key), flat.get(keys.next_key(key)))
        nxt = flat.get("next")
        oob = nxt.get(keys.OUT_OF_BOUNDS, None)
        shape = (len(flat), 1)
        no_oob = torch.zeros(shape, dtype=torch.bool, device=nxt.get(keys.DONE).device)
        unsafe = no_oob if oob is None else oob.reshape(shape)
        rows.set(UNSAFE_NEXT, unsafe.bool())
        rows.set(DONE_NEXT, nxt.get(keys.DONE).reshape(shape).bool())
        self.store.add(rows)

    # ------------------------------------------------------------------- run
    def q_logits(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([features, action.float()], -1))

    @torch.no_grad()
    def risk(self, tensordict: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
        """``1 - Q(s, a)``, ``[*B, 1]``."""
        features = learner_features(self._learner, tensordict)
        return 1.0 - torch.sigmoid(self.q_logits(features, action))

    # ------------------------------------------------------------------- fit
    def fit(self, dataset, learner) -> dict[str, float]:
        rows = self.store.all()
        device = module_device(self.net)  # rows are kept on the CPU, fitted where the net is
        out: dict[str, float] = {}
        if rows is not None:
            out.update(self._fit_critic(rows.to(device), learner))
        if dataset is not None and len(dataset):
            out.update(self._set_thresholds(dataset.all().to(device), learner))
        return out

    def _fit_critic(self, rows: TensorDictBase, learner) -> dict[str, float]:
        nxt = rows.get("next")
        features = chunked(lambda r: learner_features(learner, r), rows)
        next_features = chunked(lambda r: learner_features(learner, r), nxt)
        next_action = chunked(lambda r: _deterministic_action(learner, r), nxt)
        unsafe, done = rows.get(UNSAFE_NEXT).float(), rows.get(DONE_NEXT).float()
        action = rows.get(keys.ACTION)
        loss_fn = nn.BCEWithLogitsLoss()
        total = 0.0
        for _ in range(self.epochs):
            with torch.no_grad():
                q_next = torch.sigmoid(self.q_logits(next_features, next_action))
                bootstrap = (1 - self.gamma) + self.gamma * q_next
                target = (1 - unsafe) * (done + (1 - done) * bootstrap)
            for idx in minibatches(len(rows), self.batch_size, self.generator):
                loss = loss_fn(self.q_logits(features[idx], action[idx]), target[idx])
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total += float(loss.detach()) * len(idx)
        return {
            "critic_loss": total / (self.epochs * len(rows)),
            "critic_unsafe_transitions": float(unsafe.sum()),
        }

    def _assess(self, rows: TensorDictBase, learner) -> torch.Tensor:
        """``[U_L, a_L, risk]`` of some states, ``[N, 1 + A + 1]``."""
        out = learner(rows.select(*learner.in_keys))
        action = out.get(keys.LEARNER_ACTION)
        return torch.cat([out.get(keys.LEARNER_UNCERTAINTY), action, self.risk(rows, action)], -1)

    @torch.no_grad()
    def _set_thresholds(self, states: TensorDictBase, learner) -> dict[str, float]:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            out = chunked(lambda r: self._assess(r, learner), states)
        novelty, action, risk = out[:, :1], out[:, 1:-1], out[:, -1:]
        q = 1.0 - self.alpha_h
        self.delta_h.fill_(float(torch.quantile(novelty, q)))
        self.beta_h.fill_(float(torch.quantile(risk, q)))
        labelled = states.get(keys.LABEL_SOURCE).reshape(-1) == 0
        gap = ((action - states.get(keys.LABEL)) ** 2).sum(-1)[labelled]
        self.delta_r.fill_(float(gap.mean()) if len(gap) else 0.0)
        self.beta_r.copy_(self.beta_h)
        return {name: float(getattr(self, name)) for name in ("delta_h", "beta_h", "delta_r")}


@torch.no_grad()
def _deterministic_action(learner: nn.Module, rows: TensorDictBase) -> torch.Tensor:
    """The learner's action without sampling (eval mode), its mode restored after."""
    was_training = learner.training
    learner.eval()
    try:
        return learner(rows.select(*learner.in_keys)).get(keys.LEARNER_ACTION)
    finally:
        learner.train(was_training)
