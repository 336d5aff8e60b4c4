"""DiscreteActions: a discrete action spec's encoding, so that every part carries the env's own.

TorchRL writes a discrete action in one of two encodings: an index (``Categorical(n)``, shape
``[]`` or ``[1]``, int64 by default) or a one-hot vector (``OneHot(n)``, shape ``[n]``; what
``GymEnv`` gives for a gymnasium ``Discrete`` space unless ``categorical_action_encoding=True``).
The teacher's label, the learner's action, the executed ``"action"``, the aggregated
``"label"`` and the record all hold the env's encoding and dtype; :class:`DiscreteActions`
converts between it and class indices, checks that a value is in it, and gives the rules that
compare two actions (SafeDAgger's gap, EnsembleDAgger's, the critics' inputs) a float
feature vector: the one-hot vector divided by ``sqrt(2)``, so that the Euclidean distance
between two actions is 1 where they differ and 0 where they agree (its square too).

``MultiCategorical`` and ``MultiOneHot`` specs (several discrete choices per step) are refused
with a ``NotImplementedError`` that names the spec: a learner with one head per choice is not
built here yet.

Examples:
    >>> import torch
    >>> from torchrl.data import Categorical, OneHot
    >>> actions = DiscreteActions.from_spec(OneHot(4, dtype=torch.int64))  # as GymEnv gives
    >>> actions.n, actions.one_hot, actions.shape
    (4, True, torch.Size([4]))
    >>> actions.encode(torch.tensor([2, 0])).tolist()
    [[0, 0, 1, 0], [1, 0, 0, 0]]
    >>> actions.index(torch.tensor([[0, 0, 1, 0]]), batch_ndim=1).tolist()
    [2]
    >>> DiscreteActions.from_spec(Categorical(3)).encode(torch.tensor([1, 2])).tolist()
    [1, 2]
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import torch
from torchrl.data import (
    Categorical,
    MultiCategorical,
    MultiOneHot,
    OneHot,
    TensorSpec,
)

FEATURE_SCALE = 1.0 / math.sqrt(2.0)  # one-hot / sqrt(2): distance 1 between two actions


def is_discrete(spec: TensorSpec | None) -> bool:
    """Whether ``spec`` is a discrete action spec (``Categorical``, ``OneHot`` or their multi
    forms)."""
    return isinstance(spec, (Categorical, OneHot, MultiCategorical, MultiOneHot))


def spec_text(spec: TensorSpec | None) -> str:
    """A one-line description of a spec for error messages: its class, shape and dtype (and
    ``n`` for a discrete one)."""
    if spec is None:
        return "no spec"
    n = getattr(getattr(spec, "space", None), "n", None)
    size = "" if n is None else f"n={n}, "
    return f"{type(spec).__name__}({size}shape={list(spec.shape)}, dtype={spec.dtype})"


class DiscreteActions:
    """The encoding of one discrete action spec (see the module docstring).

    Args:
        spec: an unbatched (or batched: the trailing action dims are kept) ``Categorical`` or
            ``OneHot`` spec.
    """

    def __init__(self, spec: TensorSpec) -> None:
        if isinstance(spec, (MultiCategorical, MultiOneHot)):
            raise NotImplementedError(
                f"{spec_text(spec)}: several discrete choices per step are not supported yet "
                "(a learner with one categorical head per choice); flatten them into one "
                "Categorical of every combination, or give the env one discrete action."
            )
        if not isinstance(spec, (Categorical, OneHot)):
            raise TypeError(
                f"DiscreteActions needs a Categorical or OneHot spec, got {spec_text(spec)}."
            )
        self.spec = spec
        self.one_hot = isinstance(spec, OneHot)
        self.n = int(spec.space.n)
        self.dtype = spec.dtype
        if self.one_hot:
            self.shape = torch.Size([self.n])
        else:  # an index: [] or [1] per row (a batched spec's trailing dims are the action's)
            self.shape = torch.Size([1]) if spec.shape and spec.shape[-1] == 1 else torch.Size([])
        if self.n < 2:
            raise ValueError(f"{spec_text(spec)} has {self.n} action: nothing to choose.")

    @classmethod
    def from_spec(cls, spec: TensorSpec | None) -> DiscreteActions | None:
        """The encoding of ``spec``, or None for a continuous (or absent) spec."""
        return cls(spec) if is_discrete(spec) else None

    def __repr__(self) -> str:
        return f"DiscreteActions({spec_text(self.spec)})"

    def to_json(self) -> dict:
        """The spec as JSON data (a run's learner recipe): :func:`spec_from_json` reads it."""
        return {
            "encoding": "one_hot" if self.one_hot else "index",
            "n": self.n,
            "shape": list(self.shape),
            "dtype": str(self.dtype).removeprefix("torch."),
        }

    def batch_shape(self, action: torch.Tensor) -> torch.Size:
        """The batch dims of ``action`` (its leading dims before the encoding's)."""
        return action.shape[: action.dim() - len(self.shape)]

    def encode(self, index: torch.Tensor) -> torch.Tensor:
        """Class indices ``[*B]`` -> actions ``[*B, *shape]`` in the spec's encoding and dtype."""
        index = index.long()
        if self.one_hot:
            return torch.nn.functional.one_hot(index, self.n).to(self.dtype)
        return index.reshape(*index.shape, *self.shape).to(self.dtype)

    def index(self, action: torch.Tensor, batch_ndim: int | None = None) -> torch.Tensor:
        """Actions in the spec's encoding -> class indices ``[*B]`` (int64)."""
        if batch_ndim is None:
            batch_ndim = action.dim() - len(self.shape)
        batch = action.shape[:batch_ndim]
        if self.one_hot:
            return action.reshape(*batch, self.n).argmax(-1)
        return action.reshape(batch).long()

    def features(self, action: torch.Tensor, batch_ndim: int | None = None) -> torch.Tensor:
        """Actions -> float ``[*B, n]``: the one-hot vector over ``sqrt(2)`` (distance 1 between
        two different actions, 0 between equal ones)."""
        index = self.index(action, batch_ndim)
        return torch.nn.functional.one_hot(index, self.n).float() * FEATURE_SCALE

    def check(self, action: torch.Tensor, batch: torch.Size | tuple, name: object) -> None:
        """A ``ValueError`` naming ``name`` and the spec unless ``action`` is a batch ``batch``
        of actions in this encoding (shape, dtype family, values: indices in ``[0, n)``, one-hot
        rows with a single 1)."""
        expected = (*batch, *self.shape)
        where = f"{name!r} ({list(action.shape)}, {action.dtype})"
        if action.is_floating_point() or action.is_complex():
            raise ValueError(
                f"{where} is a float, but the env's action spec is {spec_text(self.spec)}: a "
                "discrete action is an index or a one-hot vector. A learner for a discrete spec "
                "is make_state_learner(obs_dim, action_spec=env.action_spec) (a logits head)."
            )
        if tuple(action.shape) != expected:
            raise ValueError(
                f"{where} does not fit the env's action spec {spec_text(self.spec)}: expected "
                f"shape {list(expected)}."
            )
        if self.one_hot:
            bad = ((action != 0) & (action != 1)).flatten(len(batch)).any(-1) | (
                action.reshape(*batch, self.n).sum(-1) != 1
            )
            what = "a one-hot row (a single 1)"
        else:
            bad = ((action < 0) | (action >= self.n)).reshape(batch)
            what = f"an index in [0, {self.n})"
        if bool(bad.any()):
            row = int(bad.reshape(-1).nonzero()[0])
            value = action.reshape(-1, *self.shape)[row].tolist()
            raise ValueError(
                f"{where}: flat row {row} holds {value}, which is not {what} of the env's "
                f"action spec {spec_text(self.spec)}."
            )


def spec_from_json(data: Mapping | TensorSpec | None) -> TensorSpec | None:
    """A discrete spec from :meth:`DiscreteActions.to_json`'s data (a spec or None as it is).

    Examples:
        >>> spec = spec_from_json({"encoding": "one_hot", "n": 4, "dtype": "int64"})
        >>> type(spec).__name__, spec.shape, spec.dtype
        ('OneHot', torch.Size([4]), torch.int64)
    """
    if data is None or isinstance(data, TensorSpec):
        return data
    if not isinstance(data, Mapping) or data.get("encoding") not in ("one_hot", "index"):
        raise ValueError(
            f"action_spec {data!r}: give a TensorSpec, or a discrete one as JSON data "
            "({'encoding': 'one_hot' or 'index', 'n': N, 'dtype': 'int64'})."
        )
    n, dtype = int(data["n"]), getattr(torch, str(data.get("dtype", "int64")))
    if data["encoding"] == "one_hot":
        return OneHot(n, dtype=dtype)
    return Categorical(n, shape=tuple(data.get("shape", ())), dtype=dtype)


def row_mask(mask: torch.Tensor, batch: torch.Size | tuple, like: torch.Tensor) -> torch.Tensor:
    """A per-row bool ``mask`` (``[*B]`` or ``[*B, 1]``) shaped to broadcast against ``like``
    ``[*B, *action]`` (an index action ``[*B]`` included).

    Examples:
        >>> row_mask(torch.tensor([[True], [False]]), (2,), torch.zeros(2, dtype=torch.long)).shape
        torch.Size([2])
    """
    trailing = like.dim() - len(batch)
    return mask.reshape(*batch, *([1] * trailing))


def action_distance(
    a: torch.Tensor, b: torch.Tensor, discrete: DiscreteActions | None, batch_ndim: int
) -> torch.Tensor:
    """``[*B, 1]``: the Euclidean distance between two actions ``[*B, *action]``; for a
    discrete spec 1 where they differ and 0 where they agree (:meth:`DiscreteActions.features`).

    Examples:
        >>> import torch
        >>> from torchrl.data import Categorical
        >>> actions = DiscreteActions(Categorical(3))
        >>> action_distance(torch.tensor([0, 2]), torch.tensor([0, 1]), actions, 1).flatten()
        tensor([0., 1.])
    """
    if discrete is None:
        return (a - b.to(a)).norm(dim=-1, keepdim=True)
    differ = discrete.index(a, batch_ndim) != discrete.index(b, batch_ndim)
    return differ.float().unsqueeze(-1)  # the features' distance, exactly
