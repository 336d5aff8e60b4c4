"""ImitationLoss: the learner's prediction against the aggregated label, as a TorchRL loss.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> loss = ImitationLoss(make_state_learner(3, action_dim=2))
    >>> batch = TensorDict({"observation": torch.randn(8, 3), "label": torch.zeros(8, 2)}, [8])
    >>> loss(batch)["loss_imitation"].shape
    torch.Size([])
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.objectives import LossModule

from torchrl_upms import keys
from torchrl_upms.contracts import TrainableLearner


class ImitationLoss(LossModule):
    """Mean squared error between the learner's training prediction and the label; for a
    categorical learner (one built with a discrete ``action_spec``: its ``discrete``
    attribute) the cross-entropy of its logits to the label's class.

    The prediction is ``learner.predict(*inputs)`` for a
    :class:`~torchrl_upms.contracts.TrainableLearner` (one stochastic pass of an MC-dropout
    learner ``[B, A]``, or every ensemble member ``[K, B, A]``), else the learner's mean action.
    An ensemble's ``[K, B, A]`` is compared with the label ``[B, A]`` expanded to ``[K, B, A]``:
    every member fits every row.

    A categorical learner's prediction is one stochastic pass of logits ``[B, n]`` (or
    ``[K, B, n]``); the label holds the env's encoding (an index or a one-hot vector) and is
    turned into its class. This is ours rather than torchrl's ``BCLoss(loss_function=
    "cross_entropy")`` because that loss reads the prediction from the key it reads the label
    from, takes class indices only (not the one-hot labels of a ``OneHot`` spec), runs the
    module's forward (for an MC-dropout learner the mean over every sample, not one stochastic
    pass of logits) and does not broadcast an ensemble's ``[K, B, n]``; the value is the same
    ``F.cross_entropy`` (``tests/test_discrete_actions.py`` compares the two on a plain actor).

    Args:
        learner: the module trained (its parameters are used as they are: the optimizer owns
            them).

    The keys are configurable with :meth:`set_keys` (``label``, ``prediction``).
    """

    @dataclass
    class _AcceptedKeys:
        """Keys the loss reads.

        Attributes:
            label: the action to imitate. Defaults to ``"label"``.
            prediction: the learner's output key when it has no ``predict``. Defaults to
                ``("learner", "action")``.
        """

        label: NestedKey = keys.LABEL
        prediction: NestedKey = keys.LEARNER_ACTION

    default_keys = _AcceptedKeys
    out_keys = ["loss_imitation"]

    def __init__(self, learner: TensorDictModuleBase) -> None:
        super().__init__()
        self.__dict__["learner"] = learner  # not a submodule: no functional copy of its weights

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        """The learner's in_keys and the label key."""
        return [*self.learner.in_keys, self.tensor_keys.label]

    def prediction(self, batch: TensorDictBase) -> torch.Tensor:
        """The learner's training-time prediction on ``batch``."""
        if isinstance(self.learner, TrainableLearner):
            return self.learner.predict(*[batch.get(k) for k in self.learner.in_keys])
        inputs = batch.select(*self.learner.in_keys).clone()
        return self.learner(inputs).get(self.tensor_keys.prediction)

    def forward(self, batch: TensorDictBase) -> TensorDictBase:
        """The mean squared error of :meth:`prediction` to the label (every member's, for an
        ensemble), or a categorical learner's cross-entropy, as ``"loss_imitation"``."""
        pred = self.prediction(batch)
        label = batch.get(self.tensor_keys.label)
        discrete = getattr(self.learner, "discrete", None)
        if discrete is not None or not label.is_floating_point():
            return self._cross_entropy(pred, label, discrete, batch)
        label = label.to(pred)
        if pred.dim() == label.dim() + 1:  # an ensemble: one prediction per member
            label = label.expand_as(pred)
        loss = (pred - label).pow(2).mean()
        return TensorDict({"loss_imitation": loss}, batch_size=[])

    def _cross_entropy(self, logits, label, discrete, batch) -> TensorDictBase:
        key = self.tensor_keys.label
        if discrete is None:
            raise ValueError(
                f"{key!r} holds {label.dtype} labels (a discrete action), but the learner "
                f"({type(self.learner).__name__}) is not categorical: build it with the env's "
                "discrete action_spec (make_state_learner(obs_dim, action_spec=env.action_spec))."
            )
        if label.is_floating_point():
            raise ValueError(
                f"{key!r} holds float labels, but the learner is categorical ({discrete!r}): "
                "the labels must be the env's discrete actions."
            )
        discrete.check(label, batch.batch_size, key)
        target = discrete.index(label, batch_ndim=len(batch.batch_size))
        if logits.dim() == target.dim() + 2:  # an ensemble: [K, B, n]
            target = target.expand(logits.shape[:-1])
        n = logits.shape[-1]
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, n), target.reshape(-1))
        return TensorDict({"loss_imitation": loss}, batch_size=[])
