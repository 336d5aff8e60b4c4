"""``torchrl-upms``: one installed command to train, teach, evaluate, inspect and export.

    torchrl-upms train lane --obs state --episodes 2   # a recipe: lane, pendulum, car-racing,
                                                       # metadrive
    torchrl-upms teach --input keyboard                # the lane recipe, you as the teacher
    torchrl-upms teach --env metadrive                 # MetaDrive, you as the takeover teacher
    torchrl-upms eval --run runs/lane_following/checkpoints/upms-seed0
    torchrl-upms inspect --run runs/lane_following/checkpoints/upms-seed0
    torchrl-upms inspect --run RUN --trajectory 0 --plot t0.png  # one trajectory of the record
    torchrl-upms export --run RUN --out lerobot-upms --format lerobot   # or --format minari

Every recipe takes the flags of its example (``examples/*.py``) and writes each run's folder
``OUT/checkpoints/<algorithm>-seed<seed>/``
(:func:`~torchrl_upms.trainers.run_files.run_folder`), which ``eval``, ``inspect`` and
``export`` read. ``torchrl-upms COMMAND --help`` lists a command's flags.

Examples:
    >>> main(["inspect", "--help"])
    Traceback (most recent call last):
    ...
    SystemExit: 0
"""

from __future__ import annotations

import argparse
import importlib
import sys

import torchrl_upms
from torchrl_upms.cli.extras import check_extra
from torchrl_upms.cli.flags import command_parser
from torchrl_upms.cli.parser_cache import parse_early

# The training recipes: the name on the command line -> the module with its main(argv).
RECIPES = {
    "lane": "torchrl_upms.cli.recipes.lane",
    "pendulum": "torchrl_upms.cli.recipes.pendulum",
    "car-racing": "torchrl_upms.cli.recipes.car_racing",
    "metadrive": "torchrl_upms.cli.recipes.metadrive",
    "lunar-lander": "torchrl_upms.cli.recipes.lunar_lander",
    "cart-pole": "torchrl_upms.cli.recipes.cart_pole",
}
PROG = "torchrl-upms"


def _recipe(name: str):
    return importlib.import_module(RECIPES[name])


def train(argv: list[str]) -> None:
    """``train RECIPE FLAGS``: one of :data:`RECIPES` with its example's flags."""
    parser = command_parser(
        f"{PROG} train",
        __doc__,
        "Train with a recipe (its flags: torchrl-upms train RECIPE --help).",
    )
    parser.add_argument(
        "recipe",
        choices=RECIPES,
        help="lane following, Pendulum, CarRacing, MetaDrive, LunarLander or CartPole",
    )
    parser.add_argument("flags", nargs=argparse.REMAINDER, help="the recipe's flags")
    args = parser.parse_args(argv)
    prog = f"{PROG} train {args.recipe}"
    parse_early(RECIPES[args.recipe], args.flags, prog)  # --help, a bad flag: before torch
    check_extra(parser, _recipe(args.recipe), args.recipe, args.flags, prog)
    _recipe(args.recipe).main(args.flags, prog=prog)


def teach(argv: list[str]) -> None:
    """``teach [--env RECIPE] FLAGS``: a recipe (the lane one by default) with ``--teacher
    human`` by default; the other flags are the recipe's."""
    parser = argparse.ArgumentParser(prog=f"{PROG} teach", add_help=False)
    parser.add_argument("--env", choices=RECIPES, default="lane")
    args, flags = parser.parse_known_args(argv)
    prog = f"{PROG} teach" + ("" if args.env == "lane" else f" --env {args.env}")
    parse_early(RECIPES[args.env], flags, prog, {"teacher": "human"})
    check_extra(parser, _recipe(args.env), args.env, flags, prog, {"teacher": "human"})
    _recipe(args.env).main(flags, prog=prog, defaults={"teacher": "human"})


def evaluate(argv: list[str]) -> None:
    """``eval --run DIR``: a run's saved learner scored (:mod:`~torchrl_upms.cli.eval_cmd`)."""
    parse_early("torchrl_upms.cli.eval_cmd", argv, f"{PROG} eval")
    importlib.import_module("torchrl_upms.cli.eval_cmd").main(argv, prog=f"{PROG} eval")


def inspect(argv: list[str]) -> None:
    """``inspect --run DIR``: a run's episodes (:mod:`~torchrl_upms.cli.inspect_cmd`)."""
    parse_early("torchrl_upms.cli.inspect_cmd", argv, f"{PROG} inspect")
    importlib.import_module("torchrl_upms.cli.inspect_cmd").main(argv, prog=f"{PROG} inspect")


def export(argv: list[str]) -> None:
    """``export --run DIR --out OUT --format F``: a run's episode record as a dataset
    (:mod:`~torchrl_upms.cli.export_cmd`)."""
    parse_early("torchrl_upms.cli.export_cmd", argv, f"{PROG} export")
    importlib.import_module("torchrl_upms.cli.export_cmd").main(argv, prog=f"{PROG} export")


COMMANDS = {
    "train": train,
    "teach": teach,
    "eval": evaluate,
    "inspect": inspect,
    "export": export,
}


def main(argv: list[str] | None = None) -> None:
    """The command line: ``torchrl-upms COMMAND FLAGS`` (``argv``: default ``sys.argv[1:]``)."""
    parser = command_parser(
        PROG,
        __doc__,
        "Train, teach, evaluate, inspect and export safe interactive imitation learning.",
    )
    parser.add_argument(
        "--version", action="version", version=f"%(prog)s {torchrl_upms.__version__}"
    )
    parser.add_argument("command", choices=COMMANDS, help="train, teach, eval, inspect or export")
    parser.add_argument("flags", nargs=argparse.REMAINDER, help="the command's flags")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    COMMANDS[args.command](args.flags)


if __name__ == "__main__":
    main()
