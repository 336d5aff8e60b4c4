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
import contextlib
import dataclasses
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from torchrl_upms.cli.flag_types import INT_LIST, Checked, config_type


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Every flag's help with its default, and the description and examples kept as written."""


def command_parser(prog: str | None, doc: str, description: str | None = None):
    """The parser of one command: ``description`` (default: ``doc``'s first line), and the
    examples of ``doc`` (its indented lines) at the end of ``--help``."""
    lines = doc.split("\nExamples:\n")[0].splitlines()  # not the doctests
    examples = [line[4:] for line in lines if line.startswith("    ") and line[4:5] != " "]
    return argparse.ArgumentParser(
        prog=prog,
        description=description or doc.splitlines()[0],
        epilog="examples:\n  " + "\n  ".join(examples) if examples else None,
        formatter_class=HelpFormatter,
    )


def add_output_flags(parser: argparse.ArgumentParser, progress: bool = True) -> None:
    """``--no-progress`` (with ``progress``: the command shows a tqdm bar) and ``--verbose``."""
    if progress:
        parser.add_argument(
            "--progress",
            action=argparse.BooleanOptionalAction,
            default=True,
            help="show the episodes' progress bar (tqdm)",
        )
    parser.add_argument(
        "--verbose", action="store_true", help="show torchrl's INFO messages (hidden otherwise)"
    )


@contextlib.contextmanager
def torchrl_messages(verbose: bool) -> Iterator[None]:
    """torchrl's logger at WARNING (its INFO lines, e.g. a storage's initialisation, would cut
    through the progress bar) unless ``verbose``; its level restored on exit."""
    logger = logging.getLogger("torchrl")
    level = logger.level
    if not verbose:
        logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def add_flags(parser: argparse.ArgumentParser, config_cls: type, skip: tuple = ()) -> None:
    """Adds one ``--flag`` per field of ``config_cls`` (``dict`` fields and ``skip`` left out);
    a ``bool`` field that defaults to True is ``--flag`` / ``--no-flag``, one that defaults to
    False a switch ``--flag``."""
    for f in dataclasses.fields(config_cls):
        meta = f.metadata
        if f.name in skip or meta.get("flag", True) is False or "dict" in str(f.type):
            continue
        name = "--" + f.name.replace("_", "-")
        if str(f.type) == "bool":  # --flag / --no-flag (True by default), or a switch
            action = argparse.BooleanOptionalAction if f.default else "store_true"
            parser.add_argument(name, action=action, default=f.default, help=meta.get("help"))
            continue
        parser.add_argument(
            name,
            type=config_type(config_cls, f),  # checked by the dataclass as argparse reads it
            default=f.default,
            choices=meta.get("choices"),
            help=meta.get("help"),
        )


def from_flags(config_cls: type, args: argparse.Namespace, **fixed) -> Any:
    """``config_cls`` from the parsed flags :func:`add_flags` added (and ``fixed`` values)."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    values = {k: v for k, v in vars(args).items() if k in names}
    return config_cls(**{**values, **fixed})


def algorithms_flag(parser: argparse.ArgumentParser, spec: str) -> list[str]:
    """:func:`~torchrl_upms.trainers.algorithms.parse_algorithms` for a command line: a bad
    name or an empty list is ``parser.error`` (exit 2, the known names listed) before any
    work (the registry imported here: the command's parsers need no torch)."""
    from torchrl_upms.trainers.algorithms import parse_algorithms

    try:
        return parse_algorithms(spec)
    except ValueError as err:
        parser.error(str(err))


def add_demonstration_flags(parser: argparse.ArgumentParser) -> None:
    """``--demos PATH``, ``--demos-label`` and ``--demos-episodes``: demonstrations that seed
    the aggregated set (:func:`~torchrl_upms.data.demonstrations.load_demonstrations`)."""
    from torchrl_upms.data.demonstrations import LABELS

    group = parser.add_argument_group("demonstrations in")
    group.add_argument(
        "--demos",
        default=None,
        type=Checked(_demo_source, "demonstrations"),
        help="a LeRobot v3.0 directory, a Minari dataset or a run's folder whose rows seed the "
        "aggregated set before episode 0 (with --skip-first-episode they stand in for it)",
    )
    group.add_argument(
        "--demos-label", default="auto", choices=LABELS, help="what becomes the label"
    )
    group.add_argument(
        "--demos-episodes",
        default=None,
        type=INT_LIST,
        help="only the rows of these source episodes, comma-separated (e.g. 0)",
    )


def _demo_source(text: str) -> None:
    from torchrl_upms.data.demo_sources import source_format

    source_format(Path(text))


def check_demonstration_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (exit 2) for demonstration flags that cannot work together
    (``--skip-first-episode`` or ``--demos-episodes`` without ``--demos``; each value is
    checked by its flag's type); ``args.demos_episodes`` as a list of integers."""
    if args.demos is None:
        if getattr(args, "skip_first_episode", False):
            parser.error("--skip-first-episode needs --demos (they stand in for episode 0)")
        if args.demos_episodes is not None:
            parser.error("--demos-episodes is read with --demos only")
    elif args.demos_episodes is not None:
        args.demos_episodes = [int(e) for e in str(args.demos_episodes).split(",")]
