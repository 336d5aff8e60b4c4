"""Demonstrations that seed the aggregated set before episode 0, checked against the env.

Demonstrations are labelled rows: a TensorDict ``[N]`` holding every observation key the
learner reads and ``"label"`` (the action to imitate); ``"label_source"`` (0 teacher, 1
self-label) and ``"episode"`` (the source's episode) are optional and default to 0.
:func:`~torchrl_upms.data.demonstrations.load_demonstrations` reads them from a LeRobot v3.0
directory, a Minari dataset or a run's episode record. :func:`check_demonstrations` holds them
against the env's specs before anything runs: every observation's shape (and kind: integer
pixels stay integer) and the label's shape must be the env's, each mismatch named with both
shapes; a floating observation or label is cast to the spec's dtype. Every row is checked, before
anything runs: no NaN or infinity in an observation or the label, every label inside the action
spec's bounds (a discrete spec: every label one of its actions, in its encoding and dtype;
integer labels in the other encoding, indices or one-hot rows, are turned into it), and at
least one row; the key and the first bad row are named.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl.data import Bounded, Composite, Unbounded
    >>> obs_spec = Composite(observation=Unbounded(shape=(3,)))
    >>> action_spec = Bounded(-1.0, 1.0, shape=(2,))
    >>> demos = TensorDict({"observation": torch.randn(5, 3), "label": torch.zeros(5, 2)}, [5])
    >>> rows = check_demonstrations(demos, ["observation"], obs_spec, action_spec)
    >>> rows["label_source"].flatten().tolist(), rows["episode"].shape
    ([0, 0, 0, 0, 0], torch.Size([5, 1]))
    >>> demos["observation"] = torch.randn(5, 2)
    >>> check_demonstrations(demos, ["observation"], obs_spec, action_spec)
    Traceback (most recent call last):
    ...
    ValueError: The demonstrations' 'observation' has shape [2] per row; the env's observation spec says [3].
"""  # noqa: E501

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import NestedKey, TensorDict, TensorDictBase
from torchrl.data import TensorSpec

from torchrl_upms import keys
from torchrl_upms.checks import check_instance
from torchrl_upms.modules.discrete_actions import DiscreteActions


class DemonstrationsError(ValueError, KeyError):
    """Demonstrations that do not fit this run: a key the learner reads is missing (a
    ``KeyError``), or a shape, dtype or value does not fit the env's specs (a ``ValueError``);
    the reason in the message, unquoted."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _shape(value: torch.Size | Sequence[int]) -> list[int]:
    return [int(d) for d in value]


def _fit(name: str, value: torch.Tensor, shape, dtype: torch.dtype, spec_name: str):
    """``value`` ``[N, *shape]`` with the spec's dtype (a floating value is cast)."""
    if _shape(value.shape[1:]) != _shape(shape):
        raise ValueError(
            f"The demonstrations' {name} has shape {_shape(value.shape[1:])} per row; the env's "
            f"{spec_name} says {_shape(shape)}."
        )
    if value.dtype == dtype:
        return value
    if value.is_floating_point() and dtype.is_floating_point:
        return value.to(dtype)
    raise ValueError(
        f"The demonstrations' {name} is {value.dtype}; the env's {spec_name} is {dtype}."
    )


def _list(value: torch.Tensor) -> list[float] | float:
    flat = [round(float(v), 6) for v in value.reshape(-1)]
    return flat[0] if len(set(flat)) == 1 else flat


def _bounds(spec: TensorSpec) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """A continuous spec's bounds (None, None: unbounded, or not a box)."""
    space = getattr(spec, "space", None)
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if not isinstance(low, torch.Tensor) or not isinstance(high, torch.Tensor):
        return None, None
    if not low.is_floating_point():
        return None, None
    return low.cpu(), high.cpu()


def _check_rows(name: str, value: torch.Tensor, ok: torch.Tensor, what: str) -> None:
    """Raises naming the first row of ``value`` where ``ok`` fails, and its value."""
    good = ok.reshape(ok.shape[0], -1).all(-1)
    if bool(good.all()):
        return
    row = int((~good).nonzero()[0])
    raise ValueError(
        f"The demonstrations' {name} is {what} at row {row} (of {value.shape[0]} rows): "
        f"{value[row].reshape(-1)[:8].tolist()}."
    )


def check_demonstrations(
    demonstrations: TensorDictBase,
    obs_keys: Sequence[NestedKey],
    observation_spec: TensorSpec,
    action_spec: TensorSpec,
) -> TensorDict:
    """The rows of ``demonstrations`` the aggregated set stores, checked against the env.

    Args:
        demonstrations: a TensorDict ``[N]`` (see the module's docs).
        obs_keys: the observation keys the learner reads.
        observation_spec: the env's unbatched observation spec.
        action_spec: the env's unbatched action spec (the label's shape).

    Raises:
        TypeError: ``demonstrations`` is not a TensorDict.
        KeyError: an observation key or ``"label"`` is missing (named).
        ValueError: a shape or dtype does not fit the env's (both named), a batch that is not
            one-dimensional or empty, a NaN or an infinity in an observation or the label, or a
            label outside the action spec's bounds (the key and the first bad row named).
    """
    check_instance("demonstrations", demonstrations, TensorDictBase)
    if demonstrations.batch_dims != 1:
        raise ValueError(
            f"demonstrations must be a TensorDict of rows [N]; got batch size "
            f"{_shape(demonstrations.batch_size)}."
        )
    n = demonstrations.shape[0]
    if n == 0:
        raise ValueError("The demonstrations hold no row (an empty dataset).")
    present = set(demonstrations.keys(True, True))
    wanted = [*obs_keys, keys.LABEL]
    missing = [k for k in wanted if k not in present]
    if missing:
        raise KeyError(f"The demonstrations lack {missing}; they hold {sorted(map(str, present))}.")
    out = TensorDict({}, batch_size=[n])
    for key in obs_keys:
        spec = observation_spec[key]
        value = demonstrations.get(key)
        value = _fit(repr(key), value, spec.shape, spec.dtype, "observation spec")
        if value.is_floating_point():
            _check_rows(repr(key), value, torch.isfinite(value), "not finite")
        out.set(key, value)
    discrete = DiscreteActions.from_spec(action_spec)
    if discrete is not None:  # the env's encoding and dtype, each row one of its n actions
        given = demonstrations.get(keys.LABEL)
        given = _as_encoding(given, discrete, n)
        label = _fit(repr(keys.LABEL), given, discrete.shape, discrete.dtype, "action spec")
        discrete.check(label, (n,), f"the demonstrations' {keys.LABEL!r}")
        out.set(keys.LABEL, label)
        return _with_sources(out, demonstrations, n)
    label = _fit(
        repr(keys.LABEL),
        demonstrations.get(keys.LABEL),
        action_spec.shape,
        torch.float32,
        "action spec",
    )
    _check_rows(repr(keys.LABEL), label, torch.isfinite(label), "not finite")
    low, high = _bounds(action_spec)
    if low is not None and high is not None:
        inside = (label >= low.to(label.dtype)) & (label <= high.to(label.dtype))
        _check_rows(
            repr(keys.LABEL),
            label,
            inside,
            f"outside the action spec's bounds [{_list(low)}, {_list(high)}]",
        )
    out.set(keys.LABEL, label)
    return _with_sources(out, demonstrations, n)


def _as_encoding(label: torch.Tensor, discrete: DiscreteActions, n: int) -> torch.Tensor:
    """Integer labels in the other discrete encoding (indices for a one-hot spec, as a Minari
    dataset holds them, or one-hot rows for an index spec) turned into the spec's; anything
    else as it is (the checks then name what does not fit)."""
    if label.is_floating_point() or label.dtype == torch.bool:
        return label
    if discrete.one_hot and tuple(label.shape) in ((n,), (n, 1)):
        if bool(((label >= 0) & (label < discrete.n)).all()):
            return discrete.encode(label.reshape(n))
    if not discrete.one_hot and tuple(label.shape) == (n, discrete.n):
        one_hot = ((label == 0) | (label == 1)).all() and (label.sum(-1) == 1).all()
        if bool(one_hot):
            return discrete.encode(label.argmax(-1))
    return label


def _with_sources(out: TensorDict, demonstrations: TensorDictBase, n: int) -> TensorDict:
    """``out`` with ``"label_source"`` and ``"episode"`` (0 where the demonstrations lack them)."""
    for key in (keys.LABEL_SOURCE, keys.EPISODE):
        value = demonstrations.get(key, None)
        value = torch.zeros(n, 1, dtype=torch.long) if value is None else value.long()
        out.set(key, value.reshape(n, 1))
    return out
