"""Argument checks shared by every constructor: the argument named, and its value, in the error.

A wrong type is a ``TypeError`` (a ``bool`` is no number here, though Python counts it as an
int); a value of the right type out of range, NaN, or an infinity where a finite number is
needed is a ``ValueError``. Each check returns the value unchanged, so a constructor checks
every argument up front, before it builds or writes anything.

Examples:
    >>> check_real("max_yaw_rate", 6.28, low=0, low_open=True)
    6.28
    >>> check_real("max_yaw_rate", -2.0, low=0, low_open=True)
    Traceback (most recent call last):
    ...
    ValueError: max_yaw_rate must be > 0, got -2.0.
    >>> check_real("max_yaw_rate", float("nan"), low=0, low_open=True)
    Traceback (most recent call last):
    ...
    ValueError: max_yaw_rate must be a finite number > 0, got nan.
    >>> check_int("seed", "abc")
    Traceback (most recent call last):
    ...
    TypeError: seed must be an int, got 'abc' (str).
    >>> check_int("num_envs", True, low=1)
    Traceback (most recent call last):
    ...
    TypeError: num_envs must be an int >= 1, got True (bool).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any


def describe_range(low, high, low_open: bool = False, high_open: bool = False) -> str:
    """What a range allows, as the errors say it: ``" >= 1"``, ``" in [0, 1)"`` (empty: any).

    Examples:
        >>> describe_range(0, 1, high_open=True), describe_range(1, None)
        (' in [0, 1)', ' >= 1')
    """
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high}"
    return ""


def _type_error(name: str, value: Any, what: str, optional: bool) -> TypeError:
    none = " (or None)" if optional else ""
    return TypeError(f"{name} must be {what}{none}, got {value!r} ({type(value).__name__}).")


def in_range(x, low, high, low_open: bool = False, high_open: bool = False) -> bool:
    """Whether ``x`` lies in the range (:func:`describe_range`)."""
    if low is not None and (x <= low if low_open else x < low):
        return False
    return not (high is not None and (x >= high if high_open else x > high))


def check_real(
    name: str,
    value: Any,
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    finite: bool = True,
    optional: bool = False,
) -> Any:
    """``value`` is a real number (not a bool), not NaN, finite unless ``finite=False``, and
    within ``low`` / ``high`` (excluded with ``low_open`` / ``high_open``); None passes when
    ``optional``."""
    if value is None and optional:
        return value
    bound = describe_range(low, high, low_open, high_open)
    what = ("a finite number" if finite else "a number") + bound
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _type_error(name, value, what, optional)
    x = float(value)
    if math.isnan(x) or (finite and math.isinf(x)):
        raise ValueError(f"{name} must be {what}, got {value!r}.")
    if not in_range(x, low, high, low_open, high_open):
        raise ValueError(f"{name} must be{bound}, got {value!r}.")
    return value


def check_positive(name: str, value: Any, *, optional: bool = False) -> Any:
    """``value`` is a finite number > 0."""
    return check_real(name, value, low=0, low_open=True, optional=optional)


def check_probability(name: str, value: Any) -> Any:
    """``value`` is a number in ``[0, 1]``."""
    return check_real(name, value, low=0, high=1)


def check_int(
    name: str,
    value: Any,
    low: int | None = None,
    high: int | None = None,
    *,
    optional: bool = False,
) -> Any:
    """``value`` is an integer (a Python or NumPy int, not a bool) within ``[low, high]``;
    None passes when ``optional``."""
    if value is None and optional:
        return value
    bound = describe_range(low, high)
    what = "an int" + bound
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise _type_error(name, value, what, optional)
    if not in_range(int(value), low, high, False, False):
        raise ValueError(f"{name} must be{bound}, got {value!r}.")
    return value


def check_bool(name: str, value: Any) -> bool:
    """``value`` is a bool."""
    if not isinstance(value, bool):
        raise _type_error(name, value, "a bool", False)
    return value


def check_instance(name: str, value: Any, cls: type | tuple[type, ...], *, optional: bool = False):
    """``value`` is an instance of ``cls`` (None passes when ``optional``)."""
    if value is None and optional:
        return value
    if not isinstance(value, cls):
        classes = cls if isinstance(cls, tuple) else (cls,)
        what = " or ".join(f"a {c.__name__}" for c in classes)
        raise _type_error(name, value, what, optional)
    return value


def check_callable(name: str, value: Any, *, optional: bool = False) -> Any:
    """``value`` is callable (None passes when ``optional``)."""
    if value is None and optional:
        return value
    if not callable(value):
        raise _type_error(name, value, "a callable", optional)
    return value


def check_choice(name: str, value: Any, choices: Sequence) -> Any:
    """``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name}={value!r} is not one of {tuple(choices)}.")
    return value


def check_length(name: str, value: Any, length: int) -> Sequence:
    """``value`` is a tuple or list of ``length`` items."""
    if not isinstance(value, (tuple, list)):
        raise _type_error(name, value, f"a tuple of {length}", False)
    if len(value) != length:
        raise ValueError(f"{name} must have {length} items, got {value!r}.")
    return value


def check_size(name: str, value: Any, low: int = 1) -> tuple[int, int]:
    """``value`` is an image size ``(H, W)``: two ints, each ``>= low``; returned as ints."""
    check_length(f"{name} (H, W)", value, 2)
    for i, size in enumerate(value):
        check_int(f"{name}[{i}]", size, low=low)
    return int(value[0]), int(value[1])
