"""Safe interactive imitation learning on gymnasium's CarRacing-v3, learner from pixels.

The teacher has privileged access to the track (pure pursuit on the centre line, speed from
the curvature ahead) and attends while the car is more than 2 units off the centre line,
heading more than 0.35 rad off it, or slower than 10 units/s, staying in control once it has
stepped in until the mixing rule hands back. The learner sees only the 96x96 frames, resized
with torch (64x64 by default), through a CNN with MC dropout. ``"out_of_bounds"`` marks the
step on which the car leaves the road. Prints, per algorithm, the expert queries, the steps
the teacher executed, the safety violations, and the learner's return alone on fixed tracks
beside the teacher's. Writes OUT/metrics.csv and each run's folder
OUT/checkpoints/<algorithm>-seed<seed>/ (config.json, learner.pt, metrics.csv). Needs the
``box2d`` extra.

    torchrl-upms train car-racing                             # UPMS, 10 episodes x 1000 steps
    torchrl-upms train car-racing --algorithm upms,dagger --episodes 5
    torchrl-upms train car-racing --teacher human            # drive it yourself
"""

from __future__ import annotations

from typing import cast

from torchrl_upms import keys
from torchrl_upms.cli.flag_types import POSITIVE_INT
from torchrl_upms.cli.training_recipe import TrainingRecipe, entry_points
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.envs.car_racing import make_car_racing_env, make_car_racing_teacher
from torchrl_upms.record.reports import Column
from torchrl_upms.run_spec import EvaluationSpec, Recipe

ENV = "torchrl_upms.envs.car_racing.make_car_racing_env"
SCORES = ("eval_return", "eval_out_of_bounds")


class CarRacing(TrainingRecipe):
    name, doc, progress = "car-racing", __doc__ or "", True
    defaults = {"horizon": 1000, "epochs": 5, "batch_size": 64}

    def add_flags(self, parser) -> None:
        parser.add_argument(
            "--image-size",
            type=POSITIVE_INT,
            nargs=2,
            default=(64, 64),
            metavar=("H", "W"),
            help="the size the learner sees",
        )
        parser.add_argument(
            "--eval-episodes", type=POSITIVE_INT, default=3, help="fixed evaluation tracks"
        )

    def env(self, args) -> Recipe:
        return Recipe(ENV, {"image_size": args.image_size, "max_episode_steps": args.horizon})

    def spec(self, args, algorithm, seed, out):
        learner = {"camera_size": args.image_size, "action_dim": 3}
        return self.common(
            args,
            algorithm,
            seed,
            out,
            env=self.env(args),
            learner=Recipe("torchrl_upms.modules.models.make_camera_learner", learner),
            teacher=self.teacher(
                args,
                Recipe("torchrl_upms.envs.car_racing.make_car_racing_teacher", {"sticky": True}),
                mapping="car-racing",
            ),
            explorer="gaussian",
            evaluation=EvaluationSpec(self.env(args), args.horizon, self.seeds_of(args)),
        )

    def seeds_of(self, args) -> list[int]:
        """The fixed evaluation tracks' seeds."""
        return [100_000 + i for i in range(args.eval_episodes)]

    def begin(self, args, out) -> None:
        super().begin(args, out)
        self.eval_env = make_car_racing_env(tuple(args.image_size), max_episode_steps=args.horizon)
        teacher = make_car_racing_teacher(always=True, sticky=False)
        self.teacher_score = self.score_of(teacher, args, keys.TEACHER_ACTION)

    def score_of(self, actor, args, action_key=keys.LEARNER_ACTION) -> dict[str, float]:
        """Mean return and leave-the-road events over the fixed evaluation tracks."""
        runs = [
            evaluate(actor, self.eval_env, horizon=args.horizon, seed=seed, action_key=action_key)
            for seed in self.seeds_of(args)
        ]
        return {name: sum(cast(float, r[name]) for r in runs) / len(runs) for name in SCORES}

    def score(self, args, spec, learner) -> dict:
        return self.score_of(learner, args)

    def totals(self, args, rows, scores) -> dict:
        teacher = {f"teacher_{name}": value for name, value in self.teacher_score.items()}
        return {**super().totals(args, rows, scores), **teacher}

    def line(self, args, name, t) -> str:
        return (
            f"{name:>16}: {t['queries']:6d} expert queries, teacher executed "
            f"{t['teacher_steps']:6d} of {t['frames']} steps, {t['violations']} safety "
            f"violations; learner alone {t['eval_return']:7.1f} vs teacher "
            f"{t['teacher_eval_return']:7.1f}"
        )

    columns = (
        Column("expert queries", lambda t: f"{t['queries']}"),
        Column("teacher steps", lambda t: f"{t['teacher_steps']} / {t['frames']}"),
        Column("safety violations", lambda t: f"{t['violations']}"),
        Column("learner return", lambda t: f"{t['eval_return']:.1f}"),
        Column("learner off-road", lambda t: f"{t['eval_out_of_bounds']:.2f}"),
        Column("teacher return", lambda t: f"{t['teacher_eval_return']:.1f}"),
        Column("teacher off-road", lambda t: f"{t['teacher_eval_out_of_bounds']:.2f}"),
    )

    def caption(self, args, seconds) -> str:
        return (
            f"CarRacing-v3, {args.episodes} x {args.horizon} steps, frames "
            f"{tuple(args.image_size)} ({args.backend}); {args.eval_episodes} fixed evaluation "
            f"tracks; {seconds:.0f} s"
        )


RECIPE = CarRacing()
make_parser, main = entry_points(RECIPE)

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
