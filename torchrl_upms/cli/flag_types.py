"""The flags' value types: each checks one value as argparse reads it, so a bad value exits 2
with one line naming the flag and what is allowed, before anything is printed or written.

Each type is a callable ``type=`` for ``add_argument``; a check that fails raises
``argparse.ArgumentTypeError``, which argparse reports as ``argument --flag: <message>``.

Examples:
    >>> import argparse
    >>> parser = argparse.ArgumentParser(prog="demo", exit_on_error=False)
    >>> _ = parser.add_argument("--episodes", type=Number(int, low=1))
    >>> parser.parse_args(["--episodes", "3"]).episodes
    3
    >>> parser.parse_args(["--episodes", "0"])
    Traceback (most recent call last):
    ...
    argparse.ArgumentError: argument --episodes: must be >= 1, got 0
    >>> Number(float, low=0, low_open=True)("nan")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: must be a finite number > 0, got 'nan'
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from torchrl_upms.checks import describe_range, in_range


class Number:
    """An ``int`` or a finite ``float`` flag, at least ``low`` (above it with ``low_open``) and,
    with ``high``, at most ``high`` (below it with ``high_open``).

    Args:
        kind: ``int`` or ``float``.
        low: the smallest value allowed (None: any).
        low_open: ``low`` itself is refused.
        high: the largest value allowed (None: any).
        high_open: ``high`` itself is refused.

    Examples:
        >>> level = Number(float, low=0, high=1, high_open=True)
        >>> level("0.95")
        0.95
        >>> level("1")
        Traceback (most recent call last):
        ...
        argparse.ArgumentTypeError: must be a finite number in [0, 1), got 1.0
    """

    def __init__(
        self,
        kind: type,
        low: float | None = None,
        *,
        low_open: bool = False,
        high: float | None = None,
        high_open: bool = False,
    ) -> None:
        self.kind, self.low, self.low_open = kind, low, low_open
        self.high, self.high_open = high, high_open
        self.__name__ = kind.__name__

    def __call__(self, text: str) -> int | float:
        """``text`` as a number in range, else ``ArgumentTypeError`` saying what is allowed
        (the range as :mod:`~torchrl_upms.checks` words it, for the constructors and configs)."""
        bound = describe_range(self.low, self.high, self.low_open, self.high_open)
        try:
            value = self.kind(text)
        except ValueError:
            what = "an integer" if self.kind is int else "a number"
            raise argparse.ArgumentTypeError(f"must be {what}{bound}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number{bound}, got {text!r}")
        if not in_range(value, self.low, self.high, self.low_open, self.high_open):
            finite = " a finite number" if self.kind is float else ""
            raise argparse.ArgumentTypeError(f"must be{finite}{bound}, got {value}")
        return value


class ConfigValue:
    """A settings dataclass's field (``TrainerConfig.horizon``, ...) checked by the dataclass
    itself: the value is parsed as ``kind`` and ``config_cls(**{name: value})`` must accept it.

    Args:
        config_cls: the dataclass.
        name: the field.
        kind: ``int``, ``float`` or ``str``.
    """

    def __init__(self, config_cls: type, name: str, kind: type) -> None:
        self.config_cls, self.name, self.kind = config_cls, name, kind
        self.__name__ = kind.__name__

    def __call__(self, text: str) -> Any:
        """``text`` as the field's value, or ``ArgumentTypeError`` with the dataclass's reason."""
        try:
            value = self.kind(text)
        except ValueError:
            number = "an integer" if self.kind is int else "a number"
            raise argparse.ArgumentTypeError(f"must be {number}, got {text!r}") from None
        try:
            self.config_cls(**{self.name: value})
        except (TypeError, ValueError) as err:
            message = str(err).rstrip(".")
            prefix = f"{self.config_cls.__name__}.{self.name}"
            raise argparse.ArgumentTypeError(message.removeprefix(prefix).lstrip(" =")) from None
        return value


class Checked:
    """A text flag whose value ``check(text)`` accepts (it raises ``ValueError``,
    ``KeyError`` or ``FileNotFoundError`` with the reason); the text is kept as given.

    Args:
        check: the check.
        name: what the value is, for argparse's messages.
    """

    def __init__(self, check: Callable[[str], Any], name: str) -> None:
        self.check = check
        self.__name__ = name

    def __call__(self, text: str) -> str:
        """``text``, once ``check`` accepts it; else ``ArgumentTypeError`` with its reason."""
        try:
            self.check(text)
        except (ValueError, KeyError, FileNotFoundError, TypeError) as err:
            reason = str(err.args[0] if isinstance(err, KeyError) and err.args else err)
            message = reason if text in reason else f"{reason}, got {text!r}"
            raise argparse.ArgumentTypeError(message) from None
        return text


def _exists(text: str) -> None:
    if not Path(text).exists():
        raise FileNotFoundError("no such file or directory")


def _json_object(text: str) -> None:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"not JSON ({err})") from None
    if not isinstance(value, dict):
        raise ValueError("must be a JSON object, e.g. '{\"compile_signals\": true}'")


def _int_list(text: str) -> None:
    try:
        [int(part) for part in text.split(",")]
    except ValueError:
        raise ValueError("must be integers, comma-separated (e.g. 0,2)") from None


def _suffix(suffixes: tuple[str, ...], text: str) -> None:
    if Path(text).suffix not in suffixes:
        raise ValueError(f"{text}: the file must end in one of {', '.join(suffixes)}")


def suffix_type(suffixes: tuple[str, ...]) -> Checked:
    """A file flag's type: the name must end in one of ``suffixes`` (a plain object: a
    command's parser is cached, :mod:`~torchrl_upms.cli.parser_cache`)."""
    return Checked(functools.partial(_suffix, tuple(suffixes)), "file name")


def _map(text: str) -> None:
    from torchrl_upms.envs import load_map

    load_map(text)


def _algorithms(text: str) -> None:
    from torchrl_upms.trainers.algorithms import parse_algorithms

    parse_algorithms(text)


def parse_params(text: str) -> dict[str, Any]:
    """``"a=1,b=x"`` as ``{"a": 1, "b": "x"}`` (ints, floats, true/false, else strings).

    Examples:
        >>> parse_params("order=CUR,cv_thresh=0.5,free_teachers=false")
        {'order': 'CUR', 'cv_thresh': 0.5, 'free_teachers': False}
        >>> parse_params("order=CU,order=UC")
        Traceback (most recent call last):
        ...
        ValueError: order is given twice in 'order=CU,order=UC': give each once
    """
    out: dict[str, Any] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"{item!r} is not NAME=VALUE")
        if name.strip() in out:
            raise ValueError(f"{name.strip()} is given twice in {text!r}: give each once")
        value = value.strip()
        for kind in (int, float):
            try:
                out[name.strip()] = kind(value)
                break
            except ValueError:
                continue
        else:
            lower = value.lower()
            out[name.strip()] = lower == "true" if lower in ("true", "false") else value
    return out


def _params(text: str) -> None:
    parse_params(text)


EXISTING_PATH = Checked(_exists, "path")  # a file or folder that is read
JSON_OBJECT = Checked(_json_object, "JSON object")
INT_LIST = Checked(_int_list, "integer list")
MAP = Checked(_map, "map")  # loop_empty, udem1, ... or a map YAML
ALGORITHMS = Checked(_algorithms, "algorithms")  # a name, a comma-separated list or 'all'
PARAMS = Checked(_params, "parameters")  # a=1,b=x
POSITIVE_INT = Number(int, low=1)
NON_NEGATIVE_INT = Number(int, low=0)
ANY_INT = Number(int)
POSITIVE_FLOAT = Number(float, low=0, low_open=True)


def config_type(config_cls: type, field: dataclasses.Field) -> ConfigValue:
    """The :class:`ConfigValue` of one field of ``config_cls`` (its kind from the annotation)."""
    annotation = str(field.type)
    kind = str if "str" in annotation else float if "float" in annotation else int
    return ConfigValue(config_cls, field.name, kind)
