"""``torchrl-upms eval``: a run's final learner (``load_learner``) scored alone.

By default on the evaluation the run recorded in its ``config.json`` (its env recipe, horizon
and held-out starts: the scores of the run's last evaluation, reproduced); flags replace the
map, the number of envs, any argument of the env recipe, the horizon or the seeds.

    torchrl-upms eval --run runs/lane_following/checkpoints/upms-seed0
    torchrl-upms eval --run RUN --map loop_empty --num-envs 8 --seeds 1 2 3
    torchrl-upms eval --run RUN --env-kwargs '{"compile_signals": true}'
"""

from __future__ import annotations

import argparse
import copy
import json

import torch

from torchrl_upms.cli.flag_types import ANY_INT, EXISTING_PATH, JSON_OBJECT, MAP, POSITIVE_INT
from torchrl_upms.cli.flags import command_parser
from torchrl_upms.data.learner_io import load_learner
from torchrl_upms.data.scoring import score
from torchrl_upms.trainers.run_files import read_run_spec


def make_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's parser."""
    parser = command_parser(prog, __doc__, "Score a run's final learner alone on an env recipe.")
    parser.add_argument(
        "--run",
        required=True,
        type=EXISTING_PATH,
        help="the run's folder (config.json, learner.pt)",
    )
    parser.add_argument("--map", type=MAP, help="another map (None: the run's)")
    parser.add_argument("--num-envs", type=POSITIVE_INT, help="robots (None: the run's)")
    parser.add_argument(
        "--env-kwargs", type=JSON_OBJECT, help="a JSON object replacing env recipe arguments"
    )
    parser.add_argument("--horizon", type=POSITIVE_INT, help="steps (None: the run's)")
    parser.add_argument(
        "--seeds", type=ANY_INT, nargs="+", help="held-out starts (None: the run's)"
    )
    parser.add_argument(
        "--threads", type=POSITIVE_INT, default=1, help="torch threads (one, as a run's default)"
    )
    parser.add_argument("--json", action="store_true", help="print the scores as JSON")
    return parser


def parse_args(
    argv: list[str] | None, prog: str | None
) -> tuple[argparse.Namespace, argparse.ArgumentParser]:
    parser = make_parser(prog)
    return parser.parse_args(argv), parser


def with_changes(evaluation: dict, args: argparse.Namespace) -> dict:
    """The recorded evaluation with the flags' changes (a map: the env's and the metrics')."""
    evaluation = copy.deepcopy(evaluation)
    changes = {} if args.env_kwargs is None else json.loads(args.env_kwargs)  # an object
    if args.num_envs is not None:
        changes["num_envs"] = args.num_envs
    if args.map is not None:
        changes["map_name"] = args.map
        if evaluation.get("metrics") and "map_name" in evaluation["metrics"]["kwargs"]:
            evaluation["metrics"]["kwargs"]["map_name"] = args.map
    evaluation["env"]["kwargs"].update(changes)
    return evaluation


def main(argv: list[str] | None = None, *, prog: str | None = None) -> None:
    args, parser = parse_args(argv, prog)
    try:  # a folder that is not a finished run: exit 2, the missing file named
        learner = load_learner(args.run)
        recorded = read_run_spec(args.run).evaluation
    except (FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    if recorded is None:
        parser.error(f"{args.run}/config.json records no evaluation ('evaluation').")
    evaluation = recorded.to_json()
    if args.threads:
        torch.set_num_threads(args.threads)
    evaluation = with_changes(evaluation, args)
    scores = score(learner, evaluation, horizon=args.horizon, seeds=args.seeds)
    if args.json:
        print(json.dumps(scores))
        return
    env, horizon = evaluation["env"], args.horizon or evaluation["horizon"]
    print(f"{args.run}: the learner alone on {env['factory'].rpartition('.')[2]}({env['kwargs']})")
    print(f"{horizon} steps from the starts of seeds {args.seeds or evaluation['seeds']}\n")
    print("| metric | value |\n|---|---|")
    for name, value in scores.items():
        print(f"| {name} | {'n/a' if value is None else f'{value:.4f}'} |")
