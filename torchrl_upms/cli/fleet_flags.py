"""The fleet's flags: ``--fleet-robots N`` (M teachers for the env's N robots) and its
``--fleet-*`` settings, and their checks that end in ``parser.error``.

Examples:
    >>> import argparse
    >>> parser = argparse.ArgumentParser()
    >>> add_fleet_flags(parser)
    >>> args = parser.parse_args(["--fleet-robots", "4", "--fleet-teachers", "2"])
    >>> args.num_envs = None
    >>> check_fleet_flags(parser, args)
    >>> args.num_envs, args.fleet_params
    (4, {'order': 'CU'})
"""

from __future__ import annotations

import argparse
from typing import Any

from torchrl_upms.cli.flag_types import NON_NEGATIVE_INT, PARAMS, POSITIVE_INT, parse_params

# The priorities' parameters the lane rules can give (none of them has a safety critic).
FLEET_PRIORITY_DEFAULTS: dict[str, dict[str, Any]] = {
    "cur": {"order": "CU"},
    "thrifty": {"alpha_weight": 0.0},
}


def add_fleet_flags(parser: argparse.ArgumentParser) -> None:
    """``--fleet-robots N`` (a fleet: M teachers for the env's N robots,
    :class:`~torchrl_upms.fleet.teacher.FleetTeacher`) and its ``--fleet-*`` settings."""
    from torchrl_upms.fleet.priorities import priority_names

    group = parser.add_argument_group("fleet (M teachers for N robots)")
    group.add_argument(
        "--fleet-robots",
        type=POSITIVE_INT,
        default=None,
        help="N robots taught by a fleet of --fleet-teachers (the env's batch: --num-envs N)",
    )
    group.add_argument("--fleet-teachers", type=POSITIVE_INT, default=1, help="M teachers")
    group.add_argument(
        "--fleet-priority", default="cur", choices=priority_names(), help="who is attended first"
    )
    group.add_argument(
        "--fleet-priority-params",
        default=None,
        type=PARAMS,
        help="the priority's parameters, e.g. order=CUR (default: order=CU for cur, "
        "alpha_weight=0 for thrifty: the lane rules have no safety critic)",
    )
    group.add_argument(
        "--fleet-min-time", type=NON_NEGATIVE_INT, default=5, help="t_T: steps a teacher stays"
    )
    group.add_argument(
        "--fleet-reset-time",
        type=NON_NEGATIVE_INT,
        default=5,
        help="t_R: a hard reset's attended steps",
    )


def check_fleet_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (exit 2) for fleet flags that cannot work; sets ``args.num_envs``
    (None: 1, or N with ``--fleet-robots``) and ``args.fleet_params`` (the priority's)."""
    if args.fleet_robots is None:
        for name in ("teachers", "priority", "priority_params", "min_time", "reset_time"):
            if getattr(args, f"fleet_{name}") != parser.get_default(f"fleet_{name}"):
                parser.error(f"--fleet-{name.replace('_', '-')} is read with --fleet-robots only")
        args.num_envs = 1 if args.num_envs is None else args.num_envs
        return
    n, m = args.fleet_robots, args.fleet_teachers
    if m > n:
        parser.error(f"--fleet-teachers (M = {m}) must be <= --fleet-robots (N = {n})")
    if args.num_envs is None:
        args.num_envs = n
    elif args.num_envs != n:
        parser.error(
            f"--fleet-robots {n} is the env's batch: --num-envs must be {n} (or left out), "
            f"got {args.num_envs}"
        )
    try:
        params = (
            None if args.fleet_priority_params is None else parse_params(args.fleet_priority_params)
        )
    except ValueError as err:
        parser.error(f"--fleet-priority-params: {err}")
    if params is None:
        params = FLEET_PRIORITY_DEFAULTS.get(args.fleet_priority, {})
    try:
        from torchrl_upms.fleet.priorities import make_priority

        make_priority(args.fleet_priority, **params)
    except (TypeError, ValueError) as err:
        parser.error(f"--fleet-priority {args.fleet_priority} {params}: {err}")
    args.fleet_params = params
