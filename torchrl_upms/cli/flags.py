"""Command-line flags from the settings' dataclasses, and the checks that end in ``parser.error``.

Every field of a settings dataclass (``TrainerConfig``, ``BackendConfig``, ``HumanFlaws``) is
one ``--flag`` whose help text is the field's ``help``; :func:`from_flags` builds the
dataclass back from the parsed flags. This package is the only one that parses arguments.

Examples:
    >>> import argparse
    >>> from torchrl_upms.config import TrainerConfig
    >>> parser = argparse.ArgumentParser()
    >>> add_flags(parser, TrainerConfig)
    >>> config = from_flags(TrainerConfig, parser.parse_args(["--episodes", "3"]))
    >>> config.episodes, config.horizon, config.record
    (3, 512, True)
    >>> from_flags(TrainerConfig, parser.parse_args(["--no-record"])).record
    False
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from torchrl_upms.trainers.algorithms import parse_algorithms


def add_flags(parser: argparse.ArgumentParser, config_cls: type, skip: tuple = ()) -> None:
    """Adds one ``--flag`` per field of ``config_cls`` (``dict`` fields and ``skip`` left out);
    a ``bool`` field that defaults to True is ``--flag`` / ``--no-flag``."""
    for f in dataclasses.fields(config_cls):
        meta = f.metadata
        if f.name in skip or meta.get("flag", True) is False or "dict" in str(f.type):
            continue
        name = "--" + f.name.replace("_", "-")
        if str(f.type) == "bool" and f.default is True:  # --flag / --no-flag
            action = argparse.BooleanOptionalAction
            parser.add_argument(name, action=action, default=True, help=meta.get("help"))
            continue
        kind = str if "str" in str(f.type) else float if "float" in str(f.type) else int
        parser.add_argument(
            name,
            type=kind,
            default=f.default,
            choices=meta.get("choices"),
            help=meta.get("help"),
        )


def require_positive(parser: argparse.ArgumentParser, args: argparse.Namespace, *names) -> None:
    """``parser.error`` (exit 2, the flag and value named) for a flag among ``names`` below 1
    (None, an unset optional flag, passes)."""
    for name in names:
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")


def from_flags(config_cls: type, args: argparse.Namespace, **fixed) -> Any:
    """``config_cls`` from the parsed flags :func:`add_flags` added (and ``fixed`` values)."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    values = {k: v for k, v in vars(args).items() if k in names}
    return config_cls(**{**values, **fixed})



def algorithms_flag(parser: argparse.ArgumentParser, spec: str) -> list[str]:
    """:func:`parse_algorithms` for a command line: a bad name or an empty list is
    ``parser.error`` (exit 2, the known names listed) before any work."""
    try:
        return parse_algorithms(spec)
    except ValueError as err:
        parser.error(str(err))
