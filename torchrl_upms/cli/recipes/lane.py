"""Safe interactive imitation learning for lane following (the UPMS paper's experiment).

A privileged pure-pursuit teacher (gated: it steps in when the robot drifts more than 4 cm
from the lane centre) and a learner with MC dropout share control of the robot; the chosen
algorithm decides who acts at every step, what is aggregated, and the learner trains on the
aggregated data after every episode. Prints a per-episode table and a Table-I-style summary;
writes OUT/metrics.csv and OUT/fig3.png, and each run's folder
OUT/checkpoints/<algorithm>-seed<seed>/ (checkpoint, config.json, learner.pt, metrics.csv).

    torchrl-upms train lane                                   # UPMS, camera, udem1, 10 x 512
    torchrl-upms train lane --algorithm all --obs state --episodes 5
    torchrl-upms teach --input keyboard                       # teach it yourself
    python examples/lane_following.py ...                     # the same, from a checkout
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from tqdm.auto import tqdm

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flag_types import ALGORITHMS, MAP, POSITIVE_INT
from torchrl_upms.cli.flags import (
    add_flags,
    algorithms_flag,
    check_demonstration_flags,
    command_parser,
    demonstrations_from_flags,
    from_flags,
    require_positive,
    torchrl_messages,
)
from torchrl_upms.cli.fleet_flags import add_fleet_flags, check_fleet_flags
from torchrl_upms.cli.fleet_teaching import FleetTeaching
from torchrl_upms.cli.run_checks import check_run_folders
from torchrl_upms.cli.run_folder import finish_run, run_folder, train_run
from torchrl_upms.cli.teaching import Teaching, add_recipe_flags, check_teacher_flags
from torchrl_upms.config import TrainerConfig
from torchrl_upms.contracts import draw_start_poses
from torchrl_upms.data.learner_io import LEARNER_FACTORIES
from torchrl_upms.data.recipes import build, recipe
from torchrl_upms.envs import (
    ENV_KINDS,
    LANE_EXPLORERS,
    LaneEvalMetrics,
    load_map,
    make_env,
    make_teacher,
)
from torchrl_upms.envs.lane.keys import ROBOT_POSE
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.modules.explorers import EXPLORERS, make_explorer
from torchrl_upms.modules.models import MC_MODES
from torchrl_upms.record.fig3 import plot_fig3
from torchrl_upms.record.reports import (
    per_episode_table,
    summarize,
    summary_markdown,
    write_metrics_csv,
)
from torchrl_upms.record.video import record_evaluation
from torchrl_upms.trainers.algorithms import algorithm_names, make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer


def make_parser(prog: str | None = None, defaults: dict | None = None) -> argparse.ArgumentParser:
    """The recipe's parser (``defaults``: e.g. a human teacher's)."""
    parser = command_parser(prog, __doc__)
    add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))  # the shared flags
    parser.add_argument(
        "--algorithm",
        default="upms",
        type=ALGORITHMS,
        help=f"one of {algorithm_names()}, a comma-separated list, or 'all'",
    )
    parser.add_argument("--env", default="lane", choices=ENV_KINDS, help="the env kind")
    parser.add_argument(
        "--map", default="udem1", type=MAP, help="loop_empty, udem1 or a map YAML path"
    )
    parser.add_argument(
        "--obs", default="camera", choices=["camera", "state"], help="what the learner sees"
    )
    parser.add_argument(
        "--seeds", type=POSITIVE_INT, default=1, help="number of seeds (seed, seed+1, ...)"
    )
    parser.add_argument(
        "--num-envs", type=POSITIVE_INT, help="robots driven in parallel (None: 1; N of a fleet)"
    )
    parser.add_argument(
        "--eval-envs", type=POSITIVE_INT, default=4, help="robots in each evaluation"
    )
    parser.add_argument(
        "--mc",
        default="head",
        choices=MC_MODES,
        help="CNN MC dropout in the dense head only (fast) or the whole net",
    )
    parser.add_argument(
        "--explorer",
        default="uniform",
        choices=[*EXPLORERS, *LANE_EXPLORERS],
        help="the explorer of the rules that use one",
    )
    parser.add_argument(
        "--compile-signals",
        action="store_true",
        help="compile the built-in env's lane measurements (faster; counts differ by rounding)",
    )
    parser.add_argument("--out", default="runs/lane_following", help="the output folder")
    parser.add_argument("--resume", action="store_true", help="continue from OUT's checkpoints")
    parser.add_argument(
        "--video",
        action="store_true",
        help="record the final learner alone (camera | top-down) to OUT/videos/RUN.mp4 "
        "(the video extra)",
    )
    add_fleet_flags(parser)  # --fleet-robots N --fleet-teachers M ...
    add_recipe_flags(parser, defaults)  # --teacher, --demos, output
    return parser


def parse_args(
    argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
) -> argparse.Namespace:
    """The flags (``argv``: default ``sys.argv[1:]``; ``defaults``: e.g. a human teacher's),
    every value and combination checked (exit 2, the flag named) before any work."""
    parser = make_parser(prog, defaults)
    args = parser.parse_args(argv)
    check_fleet_flags(parser, args)  # sets num_envs (1, or the fleet's N)
    require_positive(parser, args, "seeds", "num_envs", "eval_envs")
    check_teacher_flags(parser, args)
    check_demonstration_flags(parser, args)
    if args.compile_signals and args.env != "lane":
        parser.error("--compile-signals is an option of the built-in env (--env lane)")
    # An unknown or empty name: exit 2, the known names listed.
    args.algorithms = algorithms_flag(parser, args.algorithm)
    check_run_folders(parser, args, args.algorithms, range(args.seed, args.seed + args.seeds))
    return args


def learner_recipe(args: argparse.Namespace) -> dict:
    """The learner as a recipe (config.json's; ``load_learner`` rebuilds it from there)."""
    if args.obs == "camera":
        return recipe("torchrl_upms.modules.models.make_camera_learner", mc=args.mc)
    return recipe("torchrl_upms.modules.models.make_state_learner", obs_dim=STATE_DIM)


def env_recipe(args: argparse.Namespace, num_envs: int, seed: int) -> dict:
    """The env of a run as a recipe (:func:`~torchrl_upms.envs.make.make_env`'s arguments)."""
    return recipe(
        "torchrl_upms.envs.make.make_env",
        kind=args.env,
        map_name=args.map,
        num_envs=num_envs,
        obs=args.obs,
        seed=seed,
        compile_signals=args.compile_signals,
    )


def write_outputs(rows: list[dict], out: Path) -> str:
    """OUT/metrics.csv, and OUT/fig3.png where matplotlib is installed; what was written."""
    write_metrics_csv(rows, out / "metrics.csv")
    try:
        plot_fig3(rows, out / "fig3.png")
    except ImportError:
        return f"{out / 'metrics.csv'} (fig3.png needs matplotlib: the examples extra)"
    return f"{out / 'metrics.csv'} and {out / 'fig3.png'}"


def main(
    argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
) -> None:
    """The recipe (``argv``: default ``sys.argv[1:]``; ``defaults``: e.g. a human teacher's)."""
    args = parse_args(argv, prog=prog, defaults=defaults)
    with torchrl_messages(args.verbose):
        run(args, prog)


def run(args: argparse.Namespace, prog: str | None) -> None:
    """Every (algorithm, seed) run of the parsed flags, then the summary and the outputs."""
    algorithms = args.algorithms
    keep_freed_memory()  # reuse freed activations (no page faults per step)
    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lane_metrics = LaneEvalMetrics(load_map(args.map))
    teaching = (  # the script, a person, or a simulated person; or M of them for N robots
        Teaching(args, out)
        if args.fleet_robots is None
        else FleetTeaching(args, out, pose_key=ROBOT_POSE)
    )

    rows: list[dict] = []
    started = time.time()
    for name in algorithms:
        for seed in range(args.seed, args.seed + args.seeds):
            print(f"\n== {name}, seed {seed}: {make_algorithm(name).description}")
            print(per_episode_table({}, 0, header=True))
            torch.manual_seed(seed)  # the learner's initial weights
            env_spec = env_recipe(args, args.num_envs, seed)
            eval_spec = env_recipe(args, args.eval_envs, seed + 10_000)
            env, eval_env = make_env(**env_spec["kwargs"]), make_env(**eval_spec["kwargs"])
            run = f"{name}-seed{seed}"
            run_dir = run_folder(out, run)  # checkpoint, config.json, learner.pt, metrics.csv
            script = make_teacher(args.env, args.map)
            # A person steers (v, omega): no key is the teacher's cruise speed.
            mapping = CommandMapping.lane(cruise=script.speed)
            env, teacher = teaching.setup(
                env, script, mapping, run=run, seed=seed, horizon=args.horizon
            )
            config = from_flags(
                TrainerConfig,
                args,
                seed=seed,
                checkpoint_dir=str(run_dir),
                log_dir=str(out / "logs"),
            )
            learner_spec = learner_recipe(args)
            learner = build(learner_spec, LEARNER_FACTORIES)
            trainer = InteractiveTrainer(
                env,
                teacher,
                learner,
                name,
                config,
                demonstrations=demonstrations_from_flags(args, learner, env, prog),
                backend=teaching.backend(),
                explorer=make_explorer(args.explorer, env.action_spec, LANE_EXPLORERS),
                eval_env=eval_env,
                eval_metrics=lane_metrics,
            )
            trainer.register_episode_hook(
                lambda row: tqdm.write(per_episode_table(row, row["episode"]))
            )
            evaluation = {
                "env": eval_spec,
                "horizon": config.eval_horizon or config.horizon,
                "seeds": [config.eval_seed],
                "metrics": recipe("torchrl_upms.cli.scoring.lane_metrics", map_name=args.map),
            }
            run_rows = train_run(
                run_dir,
                trainer,
                teaching,
                args,
                learner=learner_spec,
                env=env_spec,
                evaluation=evaluation,
                resume=args.resume,
                made=[env, eval_env],
            )
            finish_run(run_dir, run_rows)  # the run's rows (learner.pt: the trainer's)
            rows += run_rows
            if args.video:  # the final learner alone, from the evaluation's held-out starts
                video_env = make_env(args.env, args.map, num_envs=args.eval_envs, obs=args.obs)
                path = record_evaluation(
                    trainer.learner,
                    video_env,
                    out / "videos" / f"{run}.mp4",
                    horizon=config.eval_horizon or config.horizon,
                    start_poses=draw_start_poses(video_env, config.eval_seed),
                )
                print(f"wrote {path}")
            if teaching.stopped:  # ESC: this run's checkpoint is written; stop here
                break
        if teaching.stopped:
            break
    teaching.close()

    written = write_outputs(rows, out)
    print(
        f"\nTable I style ({args.env}, {args.map}, {args.obs}, {args.episodes} x "
        f"{args.horizon}; {time.time() - started:.0f} s):\n"
    )
    print(summary_markdown(summarize(rows, algorithms), seeds=args.seeds))
    print(f"\nwrote {written}")


if __name__ == "__main__":
    main()
