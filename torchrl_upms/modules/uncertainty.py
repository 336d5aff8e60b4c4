"""Learner-side uncertainty: the estimators' shared base and the learner contract.

The estimators: :class:`~torchrl_upms.modules.mc_dropout.MCDropoutUncertainty` and
:class:`~torchrl_upms.modules.ensemble.EnsembleUncertainty`.

Both read ``in_keys``, run all stochastic samples (dropout masks, or ensemble members) in one
batched forward, and write under ``prefix`` (``"learner"`` by default):

* ``(prefix, "action")``: the mean prediction ``[*B, A]``,
* ``(prefix, "variance")``: the predictive variance per action dim ``[*B, A]``,
* ``(prefix, "uncertainty")``: that variance reduced over action dims ``[*B, 1]``.

The variance is the population variance over samples (``correction=0``).

Given a discrete ``action_spec`` (``Categorical`` or ``OneHot``), the samples are logits over
the ``n`` actions and the estimator is a categorical learner: it writes

* ``(prefix, "action")``: the most probable action of the samples' mean probabilities, in the
  spec's own encoding and dtype (an index or a one-hot vector; greedy, in eval mode too);
* ``(prefix, "probs")``: those mean probabilities ``[*B, n]``;
* ``(prefix, "variance")``: the samples' variance of each probability ``[*B, n]`` (what
  DropoutDAgger's threshold reads);
* ``(prefix, "uncertainty")``: ``measure`` of the samples
  (:mod:`~torchrl_upms.modules.categorical_uncertainty`: mutual information by default, in
  ``[0, log n]``).

A NaN logit is refused with a ``ValueError`` naming the key and the spec.

The learner contract: any module writing ``("learner", "action")`` and
``("learner", "uncertainty")`` (``[*B, 1]``, ``>= 0``) on every row can be mixed; a
``predict(*inputs)`` method (both estimators here have one) is what the trainer fits.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Composite, TensorSpec

from torchrl_upms import keys
from torchrl_upms.checks import check_choice, check_instance
from torchrl_upms.modules.categorical_uncertainty import (
    CATEGORICAL_MEASURES,
    DEFAULT_MEASURE,
    categorical_statistics,
)
from torchrl_upms.modules.discrete_actions import DiscreteActions, spec_text

REDUCTIONS = ("mean", "max", "sum")


def _reduce(variance: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction == "mean":
        return variance.mean(-1, keepdim=True)
    if reduction == "max":
        return variance.amax(-1, keepdim=True)
    return variance.sum(-1, keepdim=True)


class UncertaintyBase(TensorDictModuleBase):
    """Shared key handling of the estimators (reads ``in_keys``, writes three keys)."""

    def __init__(
        self,
        in_keys: Sequence[NestedKey],
        prefix: str,
        reduction: str,
        action_spec: TensorSpec | None,
        measure: str = DEFAULT_MEASURE,
    ) -> None:
        check_choice("reduction", reduction, REDUCTIONS)
        check_choice("measure", measure, CATEGORICAL_MEASURES)
        check_instance("in_keys", in_keys, (str, list, tuple))
        check_instance("prefix", prefix, str)
        check_instance("action_spec", action_spec, TensorSpec, optional=True)
        super().__init__()
        # A sequence of keys; a lone string is one key. Nested keys go inside the sequence.
        self.in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
        self.prefix = prefix
        self.reduction = reduction
        self.action_key = (prefix, "action")
        self.variance_key = (prefix, "variance")
        self.uncertainty_key = (prefix, "uncertainty")
        # A discrete spec: a categorical learner (logits samples), see the module docstring.
        self.discrete = DiscreteActions.from_spec(action_spec)
        self.measure = measure
        self.probs_key = (prefix, keys.LEARNER_PROBS[-1])
        if self.discrete is None:
            self.out_keys = [self.action_key, self.uncertainty_key, self.variance_key]
        else:
            self.out_keys = [
                self.action_key,
                self.uncertainty_key,
                self.variance_key,
                self.probs_key,
            ]
        spec = Composite()
        if action_spec is not None:
            spec[self.action_key] = action_spec.clone()
        self._spec = spec

    @property
    def spec(self) -> Composite:
        """The spec of ``(prefix, "action")`` when one was given (unbatched)."""
        return self._spec

    def _inputs(self, tensordict: TensorDictBase) -> list[torch.Tensor]:
        inputs = []
        for key in self.in_keys:
            value = tensordict.get(key, None)
            if value is None:
                raise KeyError(f"{type(self).__name__} reads {key!r}, which is missing.")
            inputs.append(value)
        return inputs

    def samples(self, tensordict: TensorDictBase) -> torch.Tensor:
        """All stochastic predictions, ``[S, *B, A]``."""
        raise NotImplementedError

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes the mean of :meth:`samples` (the action), their per-dim variance and its reduction
        (the uncertainty ``[*B, 1]``) under the module's prefix; for a categorical learner the
        most probable action, the mean probabilities and ``measure`` (module docstring)."""
        samples = self.samples(tensordict)
        if self.discrete is not None:
            return self._write_categorical(tensordict, samples)
        mean = samples.mean(0)
        variance = samples.var(0, correction=0) if samples.shape[0] > 1 else torch.zeros_like(mean)
        tensordict.set(self.action_key, mean)
        tensordict.set(self.variance_key, variance)
        tensordict.set(self.uncertainty_key, _reduce(variance, self.reduction))
        return tensordict

    def _write_categorical(self, tensordict: TensorDictBase, logits: torch.Tensor):
        discrete = self.discrete
        assert discrete is not None
        if logits.shape[-1] != discrete.n:
            raise ValueError(
                f"{type(self).__name__} wrote logits of width {logits.shape[-1]} for "
                f"{self.action_key!r}, but the action spec is {spec_text(discrete.spec)}: the "
                f"head must have {discrete.n} outputs."
            )
        if bool(torch.isnan(logits).any()):
            raise ValueError(
                f"{type(self).__name__}'s logits for {self.action_key!r} hold NaN (action spec "
                f"{spec_text(discrete.spec)}): the network diverged or its input is NaN."
            )
        probs, variance, uncertainty = categorical_statistics(logits, self.measure)
        tensordict.set(self.action_key, discrete.encode(probs.argmax(-1)))
        tensordict.set(self.probs_key, probs)
        tensordict.set(self.variance_key, variance)
        tensordict.set(self.uncertainty_key, uncertainty)
        return tensordict
