"""argparse's undocumented parser state: its actions and its ``set_defaults`` values (the
command's cached parsers, :mod:`torchrl_upms.cli.parser_cache`, restore ``SUPPRESS`` in them
after unpickling). Written for the standard library of Python 3.10-3.13.

Examples:
    >>> import argparse
    >>> parser = argparse.ArgumentParser()
    >>> _ = parser.add_argument("--x", default=1)
    >>> parser.set_defaults(y=2)
    >>> [a.dest for a in parser_actions(parser)], parser_defaults(parser)
    (['help', 'x'], {'y': 2})
"""

from __future__ import annotations

import argparse

from torchrl_upms._utils.compat.read import read


def parser_actions(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    """Every action of ``parser`` (its arguments, ``--help`` included), in order.

    Wraps ``ArgumentParser._actions`` (the standard library's, undocumented). On a Python that
    renames it: read the new one.
    """
    return read(parser, "_actions", "python", "parser_actions")


def parser_defaults(parser: argparse.ArgumentParser) -> dict:
    """The values ``parser.set_defaults`` holds (the live mapping: writes go to the parser).

    Wraps ``ArgumentParser._defaults`` (the standard library's, undocumented).
    """
    return read(parser, "_defaults", "python", "parser_defaults")
