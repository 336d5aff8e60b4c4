"""The recipes' ``--teacher`` flags: a script, a person, or a simulated person, read into the
run spec's teacher (:func:`teacher_spec`; :class:`~torchrl_upms.human.teaching.Teaching` puts
the person in the script's place).

    parser = argparse.ArgumentParser()
    add_teacher_flags(parser)
    args = parser.parse_args()
    spec = RunSpec(..., teacher=teacher_spec(args, script_recipe, mapping="lane"))

``--teacher human`` reads ``--input keyboard|gamepad|replay`` (``--replay`` the recording, or
the ``inputs/`` folder of a run), takes over in ``--takeover hold|toggle`` mode and records
every poll to ``OUT/inputs/RUN.jsonl``; ``--teacher simulated-human`` reads the
:class:`~torchrl_upms.human.flaws.HumanFlaws` flags. A live person needs a window they see:
:func:`check_teacher_flags` exits (``parser.error``) naming the fix when SDL has no display,
before the example writes anything; a replay, and a gamepad with ``--no-view``, need none.
"""

from __future__ import annotations

import argparse
import dataclasses

from torchrl_upms.cli.flag_types import EXISTING_PATH
from torchrl_upms.cli.flags import (
    add_demonstration_flags,
    add_flags,
    add_output_flags,
    from_flags,
)
from torchrl_upms.cli.run_checks import add_run_flags
from torchrl_upms.human.flaws import HumanFlaws
from torchrl_upms.human.session import INPUTS
from torchrl_upms.human.teacher import TAKEOVER_MODES
from torchrl_upms.run_spec import Recipe, TeacherSpec

TEACHERS = ("script", "human", "simulated-human")


def add_teacher_flags(parser: argparse.ArgumentParser) -> None:
    """``--teacher``, the human's flags and the simulated human's."""
    group = parser.add_argument_group("teacher")
    group.add_argument("--teacher", default="script", choices=TEACHERS, help="who teaches")
    group.add_argument("--input", default="keyboard", choices=INPUTS, help="--teacher human")
    group.add_argument(
        "--replay",
        default=None,
        type=EXISTING_PATH,
        help="--input replay: a recording, or a run's inputs/ folder",
    )
    group.add_argument(
        "--takeover",
        default="hold",
        choices=TAKEOVER_MODES,
        help="--teacher human: take over while the button is held, or each press flips",
    )
    group.add_argument("--no-view", action="store_true", help="--teacher human: no window")
    group.add_argument("--screenshot", default=None, help="save the live view there (PNG)")
    add_flags(group, HumanFlaws)  # type: ignore[arg-type]  # a group adds arguments alike


def add_recipe_flags(
    parser: argparse.ArgumentParser,
    defaults: dict | None = None,
    *,
    progress: bool = True,
) -> None:
    """A training recipe's last flags: who teaches, ``--demos``, the output's, then ``defaults``.

    Args:
        parser: the recipe's parser, its own flags added.
        defaults: flag values that replace the recipe's defaults (a caller's settings).
        progress: whether the recipe shows a progress bar (``--no-progress``).

    Examples:
        >>> parser = argparse.ArgumentParser()
        >>> add_recipe_flags(parser, {"teacher": "simulated-human"}, progress=False)
        >>> args = parser.parse_args([])
        >>> args.teacher, args.demos, hasattr(args, "progress")
        ('simulated-human', None, False)
    """
    add_teacher_flags(parser)  # --teacher script|human|simulated-human and their flags
    add_demonstration_flags(parser)  # --demos PATH and how its rows are read
    add_output_flags(parser, progress=progress)  # --no-progress, --verbose
    add_run_flags(parser)  # --replace
    parser.set_defaults(**(defaults or {}))


# The teacher flags that apply to one kind of teacher only (their argument names).
HUMAN_ONLY = ("input", "replay", "takeover", "no_view", "screenshot")
FLAWS = tuple(f.name for f in dataclasses.fields(HumanFlaws))


def check_flags_apply(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` for a teacher flag given (not at its default) that the chosen
    ``--teacher`` does not read: a person's flags, the simulated person's flaws, and
    ``--screenshot`` without a live view.

    Examples:
        >>> parser = argparse.ArgumentParser(prog="train")
        >>> add_teacher_flags(parser)
        >>> check_flags_apply(parser, parser.parse_args(["--teacher", "human"]))
        >>> check_flags_apply(parser, parser.parse_args(["--takeover", "toggle"]))
        Traceback (most recent call last):
        ...
        SystemExit: 2
    """
    owners = {name: "human" for name in HUMAN_ONLY} | {name: "simulated-human" for name in FLAWS}
    for name, owner in owners.items():
        if owner != args.teacher and getattr(args, name) != parser.get_default(name):
            flag = "--" + name.replace("_", "-")
            parser.error(f"{flag} applies to --teacher {owner} only, not {args.teacher}")
    if args.screenshot is not None and (args.no_view or args.input == "replay"):
        parser.error("--screenshot saves the live view: not with --no-view or --input replay")


def check_teacher_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Errors out (``parser.error``) on flags that cannot work together, or that the chosen
    teacher does not read (:func:`check_flags_apply`)."""
    check_flags_apply(parser, args)
    if args.teacher != "human":
        return
    if getattr(args, "num_envs", 1) != 1 and getattr(args, "fleet_robots", None) is None:
        parser.error(
            f"--teacher human drives one robot: --num-envs 1, got {args.num_envs} (or teach a "
            "fleet: --fleet-robots N)"
        )
    if args.input == "replay" and args.replay is None:
        parser.error("--input replay needs --replay (a recording, or a run's inputs/ folder)")
    if args.input != "replay" and args.replay is not None:
        parser.error("--replay is read with --input replay only")
    if getattr(args, "backend", "direct") != "direct":
        parser.error("--teacher human runs in this process: --backend direct")
    if args.input != "replay" and (args.input == "keyboard" or not args.no_view):
        check_display(parser, args)


def check_display(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """A live person needs a window they see (the keyboard's keys arrive there): no display
    (SDL's ``dummy`` or ``offscreen`` driver) is an error naming the fix, before any work."""
    from torchrl_upms.human.pygame_window import DISPLAY_FIX, require_display

    needs = "the keyboard's window" if args.input == "keyboard" else "the live view"
    fix = DISPLAY_FIX + "; or replay a recording without a window: --input replay --replay PATH"
    if args.input == "gamepad":
        fix += "; or teach with the gamepad and no window: --no-view"
    try:
        require_display(f"--teacher human --input {args.input} ({needs})", fix)
    except (ImportError, RuntimeError) as err:
        parser.error(str(err))


def teacher_spec(
    args: argparse.Namespace,
    script: Recipe,
    *,
    mapping: str | None = None,
    person_env: dict | None = None,
) -> TeacherSpec:
    """The run spec's teacher from the ``--teacher`` flags: the scripted teacher ``script``,
    or a person (steering through ``mapping``, on the env with ``person_env`` replacing
    arguments) or a simulated person (the ``HumanFlaws`` flags) in its place."""
    simulated = args.teacher == "simulated-human"
    return TeacherSpec(
        script,
        kind=args.teacher,
        input=args.input,
        replay=args.replay,
        takeover=args.takeover,
        view=not args.no_view,
        screenshot=args.screenshot,
        flaws=dataclasses.asdict(from_flags(HumanFlaws, args)) if simulated else {},
        mapping=mapping,
        person_env=person_env or {},
    )
