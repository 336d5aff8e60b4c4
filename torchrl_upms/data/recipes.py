"""Recipes: how to rebuild a part of a run (a learner, an env) as plain JSON data.

A recipe is ``{"factory": "<dotted path>", "kwargs": {...}}``: the factory's importable name
and its keyword arguments, with JSON values only. :func:`build` calls the factory, but only
one of the ``allowed`` dotted paths or one given in ``factories=`` (a mapping from the name
to the callable, for factories of your own): a run's folder never imports arbitrary code.

Examples:
    >>> r = recipe("torchrl_upms.modules.models.make_state_learner", obs_dim=3, hidden=(8,))
    >>> r
    {'factory': 'torchrl_upms.modules.models.make_state_learner', 'kwargs': {'obs_dim': 3, 'hidden': [8]}}
    >>> allowed = ("torchrl_upms.modules.models.make_state_learner",)
    >>> type(build(r, allowed)).__name__
    'MCDropoutUncertainty'
    >>> build({"factory": "os.system", "kwargs": {}}, allowed)
    Traceback (most recent call last):
    ...
    ValueError: Unknown factory 'os.system' in the recipe; known: ['torchrl_upms.modules.models.make_state_learner'] (give factories={'os.system': callable} for one of your own).
"""  # noqa: E501

from __future__ import annotations

import importlib
import json
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from torchrl_upms.checks import check_instance


def _jsonable(value: Any) -> Any:
    """``value`` as JSON reads it back (tuples become lists)."""
    return json.loads(json.dumps(value))


def recipe(factory: str, **kwargs: Any) -> dict[str, Any]:
    """The recipe calling ``factory(**kwargs)``; a value JSON cannot hold is a TypeError."""
    check_instance("factory", factory, str)
    try:
        return {"factory": factory, "kwargs": _jsonable(kwargs)}
    except TypeError as err:
        raise TypeError(f"recipe({factory!r}): kwargs must be JSON values: {err}") from None


def resolve(
    name: str, allowed: Sequence[str], factories: Mapping[str, Callable] | None = None
) -> Callable:
    """The callable named ``name``: from ``factories``, else one of the ``allowed`` paths."""
    if factories and name in factories:
        return factories[name]
    if name not in allowed:
        hint = f"give factories={{{name!r}: callable}} for one of your own"
        known = list(allowed)
        raise ValueError(f"Unknown factory {name!r} in the recipe; known: {known} ({hint}).")
    module, _, attr = name.rpartition(".")
    return getattr(importlib.import_module(module), attr)


def build(
    spec: Mapping[str, Any],
    allowed: Sequence[str],
    factories: Mapping[str, Callable] | None = None,
    **overrides: Any,
) -> Any:
    """``factory(**kwargs, **overrides)`` of the recipe ``spec`` (see the module's docs)."""
    check_instance("recipe", spec, Mapping)
    missing = {"factory", "kwargs"} - set(spec)
    if missing:
        raise ValueError(f"The recipe {dict(spec)} lacks {sorted(missing)}.")
    factory = resolve(spec["factory"], allowed, factories)
    return factory(**{**spec["kwargs"], **overrides})
