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

import copy
from pathlib import Path

from tqdm.auto import tqdm

from torchrl_upms.cli import training_recipe
from torchrl_upms.cli.flag_types import MAP, POSITIVE_INT
from torchrl_upms.cli.fleet_flags import add_fleet_flags, check_fleet_flags
from torchrl_upms.cli.fleet_teaching import FleetTeaching
from torchrl_upms.cli.training_recipe import TrainingRecipe, entry_points
from torchrl_upms.contracts import draw_start_poses
from torchrl_upms.envs import ENV_KINDS, LANE_EXPLORERS, make_env
from torchrl_upms.envs.lane.keys import ROBOT_POSE
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.modules.explorers import EXPLORERS
from torchrl_upms.modules.models import MC_MODES
from torchrl_upms.record.fig3 import plot_fig3
from torchrl_upms.record.reports import (
    per_episode_table,
    summarize,
    summary_markdown,
    write_metrics_csv,
)
from torchrl_upms.record.video import record_evaluation
from torchrl_upms.run_spec import EvaluationSpec, FleetSpec, Recipe

ENV = "torchrl_upms.envs.make.make_env"


class Lane(TrainingRecipe):
    name, doc, progress, backend_flags, lr = "lane", __doc__ or "", True, False, None
    explorers = LANE_EXPLORERS  # the authors' lane explorer beside the generic ones
    out = "runs/lane_following"

    def add_flags(self, parser) -> None:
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
            "--num-envs",
            type=POSITIVE_INT,
            help="robots driven in parallel (None: 1; N of a fleet)",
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
        parser.add_argument("--resume", action="store_true", help="continue from OUT's checkpoints")
        parser.add_argument(
            "--video",
            action="store_true",
            help="record the final learner alone (camera | top-down) to OUT/videos/RUN.mp4 "
            "(the video extra)",
        )
        add_fleet_flags(parser)  # --fleet-robots N --fleet-teachers M ...

    def check(self, parser, args) -> None:
        check_fleet_flags(parser, args)  # sets num_envs (1, or the fleet's N)
        super().check(parser, args)  # the teacher's flags
        if args.compile_signals and args.env != "lane":
            parser.error("--compile-signals is an option of the built-in env (--env lane)")

    def seeds(self, args) -> list[int]:
        return list(range(args.seed, args.seed + args.seeds))

    def env(self, args, num_envs: int, seed: int) -> Recipe:
        """The env of a run (:func:`~torchrl_upms.envs.make.make_env`'s arguments)."""
        kwargs = dict(kind=args.env, map_name=args.map, num_envs=num_envs, obs=args.obs)
        return Recipe(ENV, {**kwargs, "seed": seed, "compile_signals": args.compile_signals})

    def spec(self, args, algorithm, seed, out):
        if args.obs == "camera":
            learner = Recipe("torchrl_upms.modules.models.make_camera_learner", {"mc": args.mc})
        else:
            learner = Recipe(
                "torchrl_upms.modules.models.make_state_learner", {"obs_dim": STATE_DIM}
            )
        fleet = None
        if args.fleet_robots is not None:
            fleet = FleetSpec(
                args.fleet_robots,
                args.fleet_teachers,
                args.fleet_priority,
                args.fleet_params,
                args.fleet_min_time,
                args.fleet_reset_time,
            )
        script = Recipe(
            "torchrl_upms.envs.make.make_teacher", {"kind": args.env, "map_name": args.map}
        )
        evaluation = EvaluationSpec(
            self.env(args, args.eval_envs, seed + 10_000),
            args.eval_horizon or args.horizon,
            [args.start_pose_seed + 100_000],  # TrainerConfig.eval_seed
            Recipe("torchrl_upms.envs.make.make_lane_metrics", {"map_name": args.map}),
            during_run=True,
        )
        return self.common(
            args,
            algorithm,
            seed,
            out,
            env=self.env(args, args.num_envs, seed),
            learner=learner,
            teacher=self.teacher(args, script, mapping="lane"),  # no key: the cruise speed
            explorer=args.explorer,
            evaluation=evaluation,
            fleet=fleet,
        )

    def make_teaching(self, args, out):
        # the script, a person, or a simulated person; or M of them for N robots
        if args.fleet_robots is None:
            return super().make_teaching(args, out)
        return FleetTeaching(out, pose_key=ROBOT_POSE)

    def started(self, args, built) -> None:
        print(
            f"\n== {built.spec.algorithm.name}, seed {built.spec.trainer.seed}: "
            f"{built.trainer.algorithm.description}"
        )
        print(per_episode_table({}, 0, header=True))
        built.trainer.register_episode_hook(
            lambda row: tqdm.write(per_episode_table(row, row["episode"]))
        )

    def report(self, args, built, rows, scores) -> None:
        spec = built.spec
        if not args.video:
            return
        # the final learner alone, from the evaluation's held-out starts
        video_env = make_env(args.env, args.map, num_envs=args.eval_envs, obs=args.obs)
        path = record_evaluation(
            built.trainer.learner,
            video_env,
            Path(args.out) / "videos" / f"{spec.name}.mp4",
            horizon=spec.trainer.eval_horizon or spec.trainer.horizon,
            start_poses=draw_start_poses(video_env, spec.trainer.eval_seed),
        )
        print(f"wrote {path}")

    def finish(self, args, out, rows, seconds) -> None:
        write_metrics_csv(rows, out / "metrics.csv")
        try:
            plot_fig3(rows, out / "fig3.png")
            written = f"{out / 'metrics.csv'} and {out / 'fig3.png'}"
        except ImportError:
            written = f"{out / 'metrics.csv'} (fig3.png needs matplotlib: the examples extra)"
        print(
            f"\nTable I style ({args.env}, {args.map}, {args.obs}, {args.episodes} x "
            f"{args.horizon}; {seconds:.0f} s):\n"
        )
        print(summary_markdown(summarize(rows, args.algorithms), seeds=args.seeds))
        print(f"\nwrote {written}")


RECIPE = Lane()
make_parser, main = entry_points(RECIPE)


def parse_args(argv=None, *, prog=None, defaults=None):
    """The recipe's flags, every value and combination checked (exit 2, the flag named)."""
    return training_recipe.parse_args(RECIPE, argv, prog=prog, defaults=defaults)


def run(args, prog=None) -> list[dict]:
    """Every run of the parsed flags (:func:`parse_args`), then the summary; the rows."""
    return training_recipe.run(copy.copy(RECIPE), args, prog)


if __name__ == "__main__":
    main()
