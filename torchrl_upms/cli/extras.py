"""The optional extra each recipe needs, named in one line when it is missing.

A recipe whose simulator is an optional package (``pyproject.toml``'s extras) is checked before
it runs, once its flags are parsed (``--help`` and argument errors answer without it): a missing
package is ``parser.error`` (exit 2) naming the extra and the line that installs it, not a
traceback from deep inside the simulator's import.

Examples:
    >>> missing_extra("lane") is None
    True
    >>> import argparse
    >>> require_extra(argparse.ArgumentParser(prog="train"), "lane")
"""

from __future__ import annotations

import argparse
import importlib.util
from types import ModuleType

# recipe -> (the extra, the modules it provides, what needs them)
EXTRAS = {
    "car-racing": ("box2d", ("Box2D",), "gymnasium's CarRacing"),
    "lunar-lander": ("box2d", ("Box2D",), "gymnasium's LunarLander"),
    "metadrive": ("metadrive", ("metadrive",), "MetaDrive"),
    "gym-hil": ("gym-hil", ("gym_hil", "mujoco"), "gym-hil's MuJoCo envs"),
}


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package missing, or a broken entry
        return False


def missing_extra(recipe: str) -> str | None:
    """The one-line message for ``recipe``'s extra when a module of it is missing, else None."""
    if recipe not in EXTRAS:
        return None
    extra, modules, what = EXTRAS[recipe]
    absent = [m for m in modules if not _installed(m)]
    if not absent:
        return None
    return (
        f"{recipe} needs the {extra} extra ({what}; {', '.join(absent)} is not installed): "
        f"pip install 'torchrl_upms[{extra}]'"
    )


def require_extra(parser: argparse.ArgumentParser, recipe: str) -> None:
    """``parser.error`` (exit 2, one line) when ``recipe``'s extra is missing."""
    message = missing_extra(recipe)
    if message is not None:
        parser.error(message)


def check_extra(
    parser: argparse.ArgumentParser,
    module: ModuleType,
    recipe: str,
    flags: list[str],
    prog: str,
    defaults: dict | None = None,
) -> None:
    """Before ``recipe`` (its ``module``) runs with ``flags``: where its extra is missing, its
    flags are parsed first (``--help``, an argument error: the recipe's own answer), then the
    missing extra is ``parser.error`` (exit 2, one line)."""
    if missing_extra(recipe) is None:
        return
    try:
        recipe_parser = module.make_parser(prog, defaults)
    except (AttributeError, TypeError):  # a recipe built another way: the extra alone
        recipe_parser = None
    if recipe_parser is not None:
        recipe_parser.parse_args(flags)
    require_extra(parser, recipe)
