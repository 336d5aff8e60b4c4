"""A categorical learner's uncertainty from its stochastic samples (MC dropout masks or
ensemble members): predictive entropy, mutual information (BALD) and the variation ratio.

With ``S`` samples of class probabilities ``p_s`` over ``n`` actions and their mean ``p``:

* ``"entropy"``: the predictive entropy ``H[p] = -sum_a p(a) log p(a)``, in ``[0, log n]``: all
  the uncertainty, the data's own (an ambiguous state) and the model's (an unfamiliar one);
* ``"mutual_information"`` (the default): ``H[p] - mean_s H[p_s]``, in ``[0, log n]``: the
  samples' disagreement only, the information a label would give about the weights (BALD,
  Houlsby et al. 2011, "Bayesian Active Learning for Classification and Preference Learning",
  eq. 3; with MC dropout, Gal, Islam and Ghahramani 2017, "Deep Bayesian Active Learning with
  Image Data", sec. 3; the entropy's split into the two parts: Depeweg et al. 2018,
  "Decomposition of Uncertainty in Bayesian Deep Learning", eq. 6);
* ``"variation_ratio"``: ``1 - (votes for the most voted action) / S``, in ``[0, 1 - 1/n]``
  (Freeman 1965; Gal et al. 2017, sec. 3): the samples' disagreement, counted in votes.

Why mutual information by default: the continuous learners' ``U_L`` is the variance of the
samples' means, the model's disagreement with itself and nothing of the data's noise; mutual
information is its categorical counterpart (an ambiguous state where every sample says
"50/50" gives a high entropy but a zero mutual information), and it keeps a scale (nats,
``<= log n``) that UPMS's ``k`` and the calibrated rule's quantiles read as they read a
variance: 0 where the samples agree. The variation ratio is coarse (``S + 1`` values) and is 0
for one sample. In eval mode (one deterministic pass) every measure but the entropy is 0.

Examples:
    >>> import torch
    >>> agree = torch.log(torch.tensor([[[0.5, 0.5]]]).expand(4, 1, 2))  # [S, B, n]
    >>> round(float(categorical_uncertainty(agree, "entropy")), 4)  # log 2: ambiguous data
    0.6931
    >>> float(categorical_uncertainty(agree, "mutual_information"))  # the samples agree
    0.0
    >>> split = torch.log(torch.tensor([[[1.0, 0.0]], [[0.0, 1.0]]]).clamp_min(1e-12))
    >>> round(float(categorical_uncertainty(split, "mutual_information")), 4)
    0.6931
    >>> float(categorical_uncertainty(split, "variation_ratio"))
    0.5
"""

from __future__ import annotations

import torch

CATEGORICAL_MEASURES = ("mutual_information", "entropy", "variation_ratio")
DEFAULT_MEASURE = "mutual_information"


def _entropy(probs: torch.Tensor, log_probs: torch.Tensor) -> torch.Tensor:
    # 0 log 0 = 0: where p underflows to 0 its log is finite (log_softmax) or clamped
    return -(probs * log_probs).sum(-1)


def categorical_statistics(
    logits: torch.Tensor, measure: str = DEFAULT_MEASURE
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The samples' mean class probabilities ``[*B, n]``, the variance of each probability over
    the samples ``[*B, n]`` (population; zeros for one sample) and their ``measure``
    ``[*B, 1]`` (one of :data:`CATEGORICAL_MEASURES`, see the module docstring), from the
    samples' ``logits`` ``[S, *B, n]``; one softmax for all three."""
    if measure not in CATEGORICAL_MEASURES:
        raise ValueError(f"measure={measure!r} is not one of {CATEGORICAL_MEASURES}.")
    log_probs = torch.log_softmax(logits, -1)
    probs = log_probs.exp()
    mean = probs.mean(0)
    s = log_probs.shape[0]
    variance = probs.var(0, correction=0) if s > 1 else torch.zeros_like(mean)
    if measure == "variation_ratio":
        votes = log_probs.argmax(-1)  # [S, *B]
        counts = torch.nn.functional.one_hot(votes, log_probs.shape[-1]).sum(0)  # [*B, n]
        return mean, variance, (1.0 - counts.amax(-1).float() / s).unsqueeze(-1)
    total = _entropy(mean, torch.log(mean.clamp_min(torch.finfo(mean.dtype).tiny)))
    if measure == "entropy":
        return mean, variance, total.clamp_min(0.0).unsqueeze(-1)
    expected = _entropy(probs, log_probs).mean(0)
    return mean, variance, (total - expected).clamp_min(0.0).unsqueeze(-1)


def categorical_summary(
    logits: torch.Tensor, measure: str = DEFAULT_MEASURE
) -> tuple[torch.Tensor, torch.Tensor]:
    """The samples' mean class probabilities ``[*B, n]`` and their ``measure`` ``[*B, 1]``
    (:func:`categorical_statistics` without the variance)."""
    mean, _, uncertainty = categorical_statistics(logits, measure)
    return mean, uncertainty


def categorical_uncertainty(logits: torch.Tensor, measure: str = DEFAULT_MEASURE) -> torch.Tensor:
    """``[*B, 1]``: ``measure`` of the samples' ``logits`` ``[S, *B, n]``
    (:func:`categorical_summary`'s second value)."""
    return categorical_summary(logits, measure)[1]
