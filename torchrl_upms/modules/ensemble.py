"""An ensemble as a learner-side uncertainty: the members stacked and run in one ``vmap``."""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Literal

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torch import nn
from torchrl.data import TensorSpec

from torchrl_upms.checks import check_instance
from torchrl_upms.modules.categorical_uncertainty import DEFAULT_MEASURE
from torchrl_upms.modules.reinitialise import reinitialise
from torchrl_upms.modules.uncertainty import UncertaintyBase


class EnsembleUncertainty(UncertaintyBase):
    """An ensemble of same-shaped networks, all run in one ``vmap``-ed forward.

    The members' parameters are stacked with :meth:`TensorDict.from_modules` (a
    ``TensorDictParams``, so they are trained by an optimizer over :meth:`parameters`), and a
    parameter-free copy of the first member is called under ``torch.vmap`` with
    ``randomness="different"``. Unlike ``tensordict.nn.EnsembleModule`` this pickles, so it
    runs in multi-process collectors.

    Args:
        modules: the members (same architecture, different initialisations).
        in_keys: the keys fed to each member, in order.
        prefix: the key prefix of the outputs.
        reduction: ``"mean"``, ``"max"`` or ``"sum"`` over action dims.
        action_spec: optional spec of the action, exposed in :attr:`spec`; a discrete one
            (``Categorical``, ``OneHot``) makes the members' outputs logits over its ``n``
            actions (a categorical learner: :mod:`~torchrl_upms.modules.uncertainty`).
        measure: a categorical learner's uncertainty
            (:data:`~torchrl_upms.modules.categorical_uncertainty.CATEGORICAL_MEASURES`).

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> nets = [nn.Sequential(nn.Linear(3, 16), nn.Tanh(), nn.Linear(16, 2)) for _ in range(5)]
        >>> learner = EnsembleUncertainty(nets)
        >>> td = learner(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        >>> learner.predict(td["observation"]).shape  # one prediction per member
        torch.Size([5, 4, 2])
        >>> bool((td["learner", "uncertainty"] > 0).all())
        True
    """

    def __init__(
        self,
        modules: Sequence[nn.Module],
        *,
        in_keys: Sequence[NestedKey] = ("observation",),
        prefix: str = "learner",
        reduction: Literal["mean", "max", "sum"] = "mean",
        action_spec: TensorSpec | None = None,
        measure: str = DEFAULT_MEASURE,
    ) -> None:
        modules = list(check_instance("modules", modules, (list, tuple, nn.ModuleList)))
        for i, module in enumerate(modules):
            check_instance(f"modules[{i}]", module, nn.Module)
        if len(modules) < 2:
            raise ValueError(f"An ensemble needs at least 2 modules, got {len(modules)}.")
        super().__init__(in_keys, prefix, reduction, action_spec, measure)
        self.params = TensorDict.from_modules(*modules, as_module=True)
        base = copy.deepcopy(modules[0]).to("meta")
        # Not registered as a submodule: its (meta) parameters must not reach optimizers.
        self.__dict__["_base"] = base
        self.num_members = len(modules)

    def train(self, mode: bool = True) -> EnsembleUncertainty:
        """Sets training mode on this module and on the functional copy the members run
        through (its dropout follows); returns ``self``."""
        super().train(mode)
        self._base.train(mode)
        return self

    def reset_parameters(self) -> None:
        """New weights for every member, in place: a fresh copy of the members' architecture
        is reinitialised (its layers' own ``reset_parameters``) once per member and copied into
        the stacked parameters (a refit from scratch, :mod:`~torchrl_upms.modules.reinitialise`)."""
        device = next(iter(self.params.values(True, True))).device
        member = copy.deepcopy(self._base).to_empty(device=device)
        with torch.no_grad():
            for i in range(self.num_members):
                reinitialise(member)
                fresh = TensorDict.from_module(member)
                for key, value in fresh.items(True, True):
                    self.params.get(key).data[i].copy_(value)

    def _call(self, params: TensorDictBase, *inputs: torch.Tensor) -> torch.Tensor:
        with params.to_module(self._base):
            return self._base(*inputs)

    def predict(self, *inputs: torch.Tensor) -> torch.Tensor:
        """Every member's prediction, ``[K, *B, A]`` (what a training loss uses)."""
        in_dims = (0,) + (None,) * len(inputs)
        return torch.vmap(self._call, in_dims, randomness="different")(self.params, *inputs)

    def samples(self, tensordict: TensorDictBase) -> torch.Tensor:
        return self.predict(*self._inputs(tensordict))
