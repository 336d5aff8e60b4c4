"""Monte-Carlo dropout as a learner-side uncertainty: every sample in one batched forward, the
layers before the first dropout once per row."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, cast

import torch
from tensordict import NestedKey, TensorDictBase
from torch import nn
from torchrl.data import TensorSpec

from torchrl_upms._utils.compat import is_batch_or_instance_norm, is_dropout
from torchrl_upms.checks import check_bool, check_instance, check_int
from torchrl_upms.modules.categorical_uncertainty import DEFAULT_MEASURE
from torchrl_upms.modules.uncertainty import UncertaintyBase

CHUNK_ELEMENTS = 1 << 20  # 4 MiB of float32 input per chunk of the expanded batch
# PyTorch's CPU matrix product takes another kernel for 1-3 rows (a matrix-vector path) that
# rounds differently; the deterministic prefix runs on at least this many rows, so its values
# are the ones the plain expanded forward (25 x rows) gives, bit for bit.
MIN_GEMM_ROWS = 4


def _flatten_batch(x: torch.Tensor, ndim: int) -> torch.Tensor:
    return x.reshape(-1, *x.shape[ndim:])


def dropout_layers(module: nn.Module) -> list[nn.Module]:
    """The dropout layers ``module`` holds (any ``p``)."""
    return [m for m in module.modules() if is_dropout(m)]


def deterministic_prefix(module: nn.Module) -> list[nn.Module]:
    """The leading layers of an ``nn.Sequential`` that hold no dropout (none otherwise).

    They map a row to the same value in every MC sample, so they can run once per row, before
    the batch is expanded. A subclass of ``nn.Sequential`` with its own ``forward`` gives none,
    and the prefix stops at a batch norm (its statistics are not row by row).

    Examples:
        >>> net = nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Dropout(0.1), nn.Linear(8, 2))
        >>> [type(m).__name__ for m in deterministic_prefix(net)]
        ['Linear', 'ReLU']
    """
    if not isinstance(module, nn.Sequential) or type(module).forward is not nn.Sequential.forward:
        return []
    prefix = []
    for layer in module:
        if dropout_layers(layer) or any(is_batch_or_instance_norm(m) for m in layer.modules()):
            break
        prefix.append(layer)
    return prefix


def _chain(layers: list[nn.Module]):
    """The layers applied one after the other (a slice of a Sequential, not re-registered)."""

    def run(x: torch.Tensor) -> torch.Tensor:
        for layer in layers:
            x = layer(x)
        return x

    return run


class MCDropoutUncertainty(UncertaintyBase):
    """Monte-Carlo dropout: ``num_samples`` stochastic passes in one batched forward.

    The input batch is repeated ``num_samples`` times along the batch dim (an expanded batch)
    and pushed through ``module`` once, so dropout draws an independent mask per sample and
    row. With ``trunk`` given, the deterministic trunk (e.g. the convolutional part of a CNN)
    runs once per row and only ``module`` (the head holding the dropout) is repeated: the fast
    option for image learners. Within ``module``, the layers of an ``nn.Sequential`` before its
    first dropout (:func:`deterministic_prefix`) also run once per row: for the default CNN
    head, ``Linear(2560, 64) + ReLU`` is 97% of the head's arithmetic. The expanded batch goes
    through in chunks of at most ``chunk_elements`` input elements, so that the activations of
    a large batch (a convolutional ``module``) stay in cache. The prefix changes no value (bit
    for bit, see ``MIN_GEMM_ROWS``). Chunks draw their masks in turn from the same generator:
    with one dropout layer in the stochastic part those are the masks of one forward (values
    equal up to float rounding), with several the same distribution. At the default
    ``chunk_elements`` the default learners' heads fit one chunk up to 655 rows x 25 samples.

    Dropout stays active while ``module`` is in training mode (TorchRL collectors do not switch
    modules to eval). In eval mode a single deterministic pass is made and the variance is 0.

    Args:
        module: maps the inputs (or the trunk's features) to an action ``[N, A]``; holds the
            dropout layers.
        num_samples: the number of MC samples (25 in the paper).
        in_keys: the keys fed to ``trunk`` (or ``module``), in order (a sequence of keys;
            write a nested key inside it, e.g. ``[("agent", "obs")]``).
        prefix: the key prefix of the outputs.
        reduction: ``"mean"`` (the paper), ``"max"`` or ``"sum"`` over action dims.
        trunk: an optional deterministic feature extractor run once per row.
        action_spec: optional spec of the action, exposed in :attr:`spec`; a discrete one
            (``Categorical``, ``OneHot``) makes ``module``'s outputs logits over its ``n``
            actions (a categorical learner: :mod:`~torchrl_upms.modules.uncertainty`).
        measure: a categorical learner's uncertainty
            (:data:`~torchrl_upms.modules.categorical_uncertainty.CATEGORICAL_MEASURES`).
        require_dropout: raise a ``ValueError`` when ``module`` has no dropout with ``p > 0``
            (every sample would be the same, ``U_L = 0`` forever); False allows it on purpose.
        chunk_elements: the most input elements of the expanded batch per forward of the
            stochastic layers (None: one forward).

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> net = nn.Sequential(nn.Linear(3, 32), nn.ReLU(), nn.Dropout(0.1), nn.Linear(32, 2))
        >>> learner = MCDropoutUncertainty(net, num_samples=25)
        >>> td = learner(TensorDict({"observation": torch.randn(8, 3)}, [8]))
        >>> td["learner", "action"].shape, td["learner", "uncertainty"].shape
        (torch.Size([8, 2]), torch.Size([8, 1]))
        >>> bool((td["learner", "uncertainty"] > 0).all())
        True
        >>> _ = learner.eval()
        >>> float(learner(td)["learner", "uncertainty"].abs().max())
        0.0
    """

    def __init__(
        self,
        module: nn.Module,
        num_samples: int = 25,
        *,
        in_keys: Sequence[NestedKey] = ("observation",),
        prefix: str = "learner",
        reduction: Literal["mean", "max", "sum"] = "mean",
        trunk: nn.Module | None = None,
        action_spec: TensorSpec | None = None,
        require_dropout: bool = True,
        measure: str = DEFAULT_MEASURE,
        chunk_elements: int | None = CHUNK_ELEMENTS,
    ) -> None:
        check_instance("module", module, nn.Module)
        check_instance("trunk", trunk, nn.Module, optional=True)
        check_int("num_samples", num_samples, low=1)
        check_int("chunk_elements", chunk_elements, low=1, optional=True)
        check_bool("require_dropout", require_dropout)
        dropouts = dropout_layers(module)
        if require_dropout and not any(m.p > 0 for m in dropouts):  # type: ignore[operator]
            raise ValueError(
                f"MCDropoutUncertainty needs dropout (p > 0) in `module`; "
                f"{type(module).__name__} has {'none' if not dropouts else 'only p = 0'}, so "
                "every sample would be the same and U_L = 0 forever. Add nn.Dropout layers "
                "(e.g. models.mlp_head(..., dropout=0.1)), use EnsembleUncertainty, or pass "
                "require_dropout=False for a deterministic learner (U_L = 0) on purpose."
            )
        super().__init__(in_keys, prefix, reduction, action_spec, measure)
        self.module = module
        self.trunk = trunk
        self.num_samples = int(num_samples)
        self.chunk_elements = chunk_elements
        # Not registered: the layers stay the module's own (one state_dict entry each).
        self.__dict__["_split"] = len(deterministic_prefix(module))

    def features(self, *inputs: torch.Tensor) -> list[torch.Tensor]:
        """The trunk's output (or the inputs themselves when there is no trunk)."""
        if self.trunk is None:
            return list(inputs)
        out = self.trunk(*inputs)
        return [out] if isinstance(out, torch.Tensor) else list(out)

    def predict(self, *inputs: torch.Tensor) -> torch.Tensor:
        """One stochastic (training-mode) or deterministic (eval) pass, ``[*B, A]``.

        This is what a training loss uses.
        """
        return self.module(*self.features(*inputs))

    def samples(self, tensordict: TensorDictBase) -> torch.Tensor:
        batch = tensordict.batch_size
        nb = len(batch)
        feats = [_flatten_batch(x, nb) for x in self.features(*self._inputs(tensordict))]
        s = self.num_samples if self.module.training else 1
        if s == 1:
            out = self.module(*feats)
            return out.reshape(1, *batch, out.shape[-1])
        stochastic = self.module
        if self._split and len(feats) == 1:  # the deterministic layers, once per row
            layers = list(cast(nn.Sequential, self.module))  # _split > 0: a Sequential
            x, n = feats[0], feats[0].shape[0]
            if n < MIN_GEMM_ROWS:  # see MIN_GEMM_ROWS: pad with copies of the first row
                x = torch.cat([x, x[:1].expand(MIN_GEMM_ROWS - n, *x.shape[1:])])
            for layer in layers[: self._split]:
                x = layer(x)
            feats, rest = [x[:n]], layers[self._split :]
            stochastic = _chain(rest)
        feats = [x.expand(s, *x.shape).reshape(-1, *x.shape[1:]) for x in feats]
        rows = feats[0].shape[0]
        step = rows
        if self.chunk_elements is not None:
            step = max(MIN_GEMM_ROWS, self.chunk_elements // max(1, feats[0][:1].numel()))
        # Chunks in order: their masks are drawn one after the other from the same generator.
        outs = [stochastic(*[x[i : i + step] for x in feats]) for i in range(0, rows, step)]
        out = outs[0] if len(outs) == 1 else torch.cat(outs)
        return out.reshape(s, *batch, out.shape[-1])
