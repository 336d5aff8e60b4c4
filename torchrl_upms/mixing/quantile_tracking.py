"""Intermittent quantile tracking (IQT): an online conformal quantile from intermittent labels.

The learner predicts an action ``a_L`` with a per-dimension spread ``sigma_L`` (MC-dropout or
ensemble standard deviation). Its interval is the box ``a_L +- q_t * sigma_L``; the score of a
labelled step is ``s_t = max_j |a*_j - a_L_j| / sigma_L_j`` (the interval misses the teacher's
action ``a*`` iff ``s_t > q_t``). Quantile tracking (Angelopoulos, Candes and Tibshirani,
*Conformal PID Control*, NeurIPS 2023) moves ``q`` up by ``lr (1 - alpha)`` after a miss and
down by ``lr alpha`` after a cover. With intermittent labels (Zhao et al., *Conformalized
Interactive Imitation Learning*, ICLR 2025, arXiv:2410.08852: the IQT update of ConformalDAgger)
a label arrives with a known probability ``p_t`` and the update is weighted by ``Omega_t / p_t``
(``Omega_t = 1`` where a label arrived)::

    q_{t+1} = q_t + lr * (Omega_t / p_t) * (err_t - alpha)

so the importance-weighted long-run miscoverage is ``alpha`` for any sequence (the sum of the
updates telescopes to ``(q_T - q_0) / lr``). The authors' code was not available to read; the
rule follows the paper's definitions. Where this differs: one quantile over the max-normalised
score (a box interval, so the joint coverage of every action dimension is what is tracked);
with a batch of envs, one step's update is the mean over its rows; the weight is clipped at
``max_weight`` (a label asked with ``p < 1 / max_weight`` would move ``q`` by more than
``lr * max_weight``: the clip bounds the jump and biases only those rare rows).

Where the tracker runs: the policy updates its working quantile every step from the labels it
just got (online, in whatever process collects), and writes each row's share of the update into
the rollout (``("conformal", "update")``). The trainer's copy folds every collected batch's
updates into the ``q`` buffer (:meth:`IntermittentQuantileTracker.observe`) and bumps a
generation counter; the next weight sync carries both to policy copies in worker processes,
which then drop their local part. In one process the two paths meet: the same updates, once.

Examples:
    >>> import torch
    >>> tracker = IntermittentQuantileTracker(alpha=0.1, lr=0.5, q_init=1.0)
    >>> scores = torch.tensor([[3.0], [0.5]])
    >>> out = tracker.step(scores, torch.tensor([[True], [True]]), torch.ones(2, 1))
    >>> out["miss"].flatten().tolist(), round(float(tracker.current()), 3)  # (0.9 - 0.1) / 2
    ([True, False], 1.2)
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.checks import check_positive, check_real
from torchrl_upms.mixing.episode_models import EpisodeModel


class IntermittentQuantileTracker(EpisodeModel):
    """The tracked quantile ``q`` and the coverage it achieved (see the module docstring).

    Args:
        alpha: the target miscoverage, in ``(0, 1)``.
        lr: the step size of the update, ``> 0`` (in units of the normalised score). The
            long-run bound on the weighted miscoverage's error is ``range(q) / (lr * labels)``:
            a run with a few hundred labels needs a large step (the default) to land within
            two points of ``alpha``; a small one drags the first episodes' misses along.
        q_init: ``q`` before the first label, ``> 0``.
        max_weight: the largest ``Omega / p`` an update uses, ``>= 1``.
        audit: the batches carry audit labels (``("conformal", "audit")``, :mod:`~torchrl_upms.
            mixing.conformal_audit`): their coverage is counted apart too.

    The run's coverage is counted on the labelled rows (``("conformal", "weight") > 0``):
    plain (the share of labels inside their interval) and importance-weighted (the quantity the
    update controls); :meth:`fit` reports both for the episode and for the run so far, with
    ``audit`` the plain coverage of the audit labels (the learner's own steps), and every
    episode the rows where the interval called an absent teacher in (``("mix",
    "impossible")`` rows the teacher drove: ``conformal_interval_calls_episode``) and the
    share of the teacher's steps they are.
    """

    q: torch.Tensor
    generation: torch.Tensor
    run_counts: torch.Tensor
    episode_counts: torch.Tensor
    audit_counts: torch.Tensor

    def __init__(
        self,
        alpha: float = 0.1,
        lr: float = 2.0,
        q_init: float = 1.0,
        max_weight: float = 10.0,
        audit: bool = False,
    ) -> None:
        super().__init__(max_rows=None)
        check_real("alpha", alpha, 0.0, 1.0, low_open=True, high_open=True)
        check_positive("lr", lr)
        check_positive("q_init", q_init)
        check_real("max_weight", max_weight, low=1.0)
        self.alpha, self.lr, self.max_weight = float(alpha), float(lr), float(max_weight)
        self.register_buffer("q", torch.tensor(float(q_init), dtype=torch.float64))
        self.register_buffer("generation", torch.tensor(0, dtype=torch.int64))
        # [labels, misses, sum of weights, sum of weights of misses], the run and the episode.
        self.register_buffer("run_counts", torch.zeros(4, dtype=torch.float64))
        self.register_buffer("episode_counts", torch.zeros(4, dtype=torch.float64))
        self.audit = bool(audit)
        if self.audit:  # [labels, misses] of the audit, the run and the episode
            self.register_buffer("audit_counts", torch.zeros(4, dtype=torch.float64))
        self._local = 0.0  # this copy's updates since the generation it last saw
        self._seen = 0
        self._calls = [0, 0]  # this episode: the interval's calls, the teacher's steps

    def current(self) -> torch.Tensor:
        """The quantile in force: the folded ``q`` and this copy's updates since (a float64
        scalar)."""
        generation = int(self.generation)
        if generation != self._seen:
            self._seen, self._local = generation, 0.0
        return (self.q + self._local).clamp_min(0.0)

    def step(
        self, scores: torch.Tensor, labelled: torch.Tensor, p_label: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """One step's rows: which labelled rows the interval missed, their weights, their share
        of the update; the working quantile moves by it.

        Args:
            scores: ``[*B, 1]`` normalised scores (any value where not labelled).
            labelled: bool ``[*B, 1]``, where a label arrived.
            p_label: ``[*B, 1]``, the probability a label was asked (``> 0`` where labelled).

        Returns:
            ``miss`` (bool), ``weight`` and ``update`` (float32), each ``[*B, 1]``.
        """
        q = self.current()
        labelled = labelled.bool()
        p = p_label.to(torch.float64)
        if bool((labelled & ~(p > 0)).any()):
            raise ValueError("a labelled row has label probability <= 0 (or NaN): p_label > 0.")
        miss = labelled & (scores.to(torch.float64) > q)
        weight = torch.where(labelled, (1.0 / p.clamp_min(1e-12)).clamp_max(self.max_weight), 0.0)
        rows = max(1, labelled.numel())
        update = self.lr * weight * (miss.to(torch.float64) - self.alpha) / rows
        update = torch.where(labelled, update, 0.0)
        self._local += float(update.sum())
        return {"miss": miss, "weight": weight.float(), "update": update.float()}

    def observe(self, batch: TensorDictBase) -> None:
        """Folds a collected batch's updates into ``q`` and counts its labels."""
        update = batch.get(keys.CONFORMAL_UPDATE, None)
        if update is None:
            return
        weight = batch.get(keys.CONFORMAL_WEIGHT).to(torch.float64)
        miss = batch.get(keys.CONFORMAL_MISS).to(torch.float64)
        labelled = (weight > 0).to(torch.float64)
        counts = torch.stack(
            [labelled.sum(), (miss * labelled).sum(), weight.sum(), (weight * miss).sum()]
        )
        self.run_counts += counts
        self.episode_counts += counts
        source, impossible = batch.get(keys.MIX_SOURCE, None), batch.get(keys.MIX_IMPOSSIBLE, None)
        if source is not None and impossible is not None:
            teacher = source == keys.SOURCE_TEACHER
            self._calls[0] += int((teacher & impossible.bool()).sum())
            self._calls[1] += int(teacher.sum())
        audited = batch.get(keys.CONFORMAL_AUDIT, None)
        if self.audit and audited is not None:
            audited = audited.to(torch.float64)
            part = torch.stack([audited.sum(), (audited * miss).sum()])
            self.audit_counts += torch.cat([part, part])
        self.q.add_(update.to(torch.float64).sum()).clamp_(min=0.0)
        self.generation += 1

    def fit(self, dataset, learner) -> dict[str, float | None]:
        """The episode's and the run's coverage (None without labels), and ``q``; the
        episode's counts restart."""
        out: dict[str, float | None] = {"conformal_q": float(self.q)}
        for name, counts in (("episode", self.episode_counts), ("run", self.run_counts)):
            labels, misses, weights, weighted_misses = counts.tolist()
            out[f"conformal_labels_{name}"] = int(labels)
            out[f"conformal_coverage_{name}"] = 1.0 - misses / labels if labels else None
            out[f"conformal_coverage_weighted_{name}"] = (
                1.0 - weighted_misses / weights if weights else None
            )
        calls, steps = self._calls
        out["conformal_interval_calls_episode"] = calls
        out["conformal_interval_share_episode"] = calls / steps if steps else None
        self._calls = [0, 0]
        if self.audit:
            run_labels, run_misses, labels, misses = self.audit_counts.tolist()
            for name, n, k in (("episode", labels, misses), ("run", run_labels, run_misses)):
                out[f"conformal_audit_labels_{name}"] = int(n)
                out[f"conformal_audit_coverage_{name}"] = 1.0 - k / n if n else None
            self.audit_counts[2:] = 0.0
        self.episode_counts.zero_()
        return out
