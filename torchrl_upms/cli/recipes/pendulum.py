"""Safe interactive imitation learning on gymnasium's Pendulum-v1 (UPMS beyond lane following).

A scripted teacher (energy swing-up, then a PD law that catches and holds the pole upright)
attends only while the pole is far from upright (|theta| > 0.4 rad) or moving fast
(|theta'| > 1.5 rad/s), and stays in control once it has stepped in until the mixing rule
hands back (sticky). An MLP learner with MC dropout shares control with it; the chosen
algorithm decides who acts and what is aggregated; the learner trains after every episode.
Prints, per algorithm, the expert queries, the steps the teacher executed, and the learner's
return alone on fixed evaluation seeds beside the teacher's on the same seeds. Writes
OUT/metrics.csv and each run's folder OUT/checkpoints/<algorithm>-seed<seed>/ (config.json,
learner.pt, metrics.csv).

    torchrl-upms train pendulum                               # UPMS, 10 episodes x 200 steps
    torchrl-upms train pendulum --algorithm all --episodes 5
    torchrl-upms train pendulum --backend process --num-collectors 2
    torchrl-upms train pendulum --teacher human --num-envs 1 # swing it up yourself
"""

from __future__ import annotations

from torchrl_upms import keys
from torchrl_upms.cli.flag_types import POSITIVE_INT
from torchrl_upms.cli.training_recipe import TrainingRecipe, entry_points
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.record.reports import Column
from torchrl_upms.run_spec import EvaluationSpec, Recipe

ENV = "torchrl_upms.envs.pendulum.make_pendulum_env"
EVAL_SEED = 100_000  # fixed starts, far from the training seeds


class Pendulum(TrainingRecipe):
    name, doc, defaults = "pendulum", __doc__ or "", {"horizon": 200, "batch_size": 64}

    def add_flags(self, parser) -> None:
        parser.add_argument(
            "--num-envs", type=POSITIVE_INT, default=4, help="pendulums per collector"
        )
        parser.add_argument(
            "--eval-envs", type=POSITIVE_INT, default=8, help="fixed evaluation seeds"
        )

    def spec(self, args, algorithm, seed, out):
        # Adam: the paper's AdaGrad at 1e-3 is for the lane CNN; this MLP fits the torque law
        # (swing-up and catch, with a switch between them) far better with Adam.
        return self.common(
            args,
            algorithm,
            seed,
            out,
            env=Recipe(ENV, {"num_envs": args.num_envs}),
            learner=Recipe(
                "torchrl_upms.modules.models.make_state_learner",
                {"obs_dim": 3, "action_dim": 1, "hidden": (128, 128)},
            ),
            teacher=self.teacher(
                args,
                Recipe("torchrl_upms.envs.pendulum.make_pendulum_teacher", {"sticky": True}),
                mapping="box",  # right: positive torque
                person_env={"num_envs": 1, "render_mode": "rgb_array"},  # one, drawn
            ),
            explorer="gaussian",
            evaluation=EvaluationSpec(
                Recipe(ENV, {"num_envs": args.eval_envs}), args.horizon, [EVAL_SEED]
            ),
        )

    def begin(self, args, out) -> None:
        super().begin(args, out)
        self.eval_env = make_pendulum_env(num_envs=args.eval_envs)
        self.teacher_score = self.evaluate(make_pendulum_teacher(), args, keys.TEACHER_ACTION)

    def evaluate(self, actor, args, action_key=keys.LEARNER_ACTION) -> float | None:
        """The return of ``actor`` alone on the evaluation seeds."""
        return evaluate(
            actor, self.eval_env, horizon=args.horizon, seed=EVAL_SEED, action_key=action_key
        )["eval_return"]

    def score(self, args, spec, learner) -> dict:
        return {"eval_return": self.evaluate(learner, args)}

    def totals(self, args, rows, scores) -> dict:
        return {**super().totals(args, rows, scores), "teacher_return": self.teacher_score}

    def line(self, args, name, t) -> str:
        return (
            f"{name:>16}: {t['queries']:5d} expert queries, teacher executed "
            f"{t['teacher_steps']:5d} of {t['frames']} steps; learner alone "
            f"{t['eval_return']:8.1f} vs teacher {t['teacher_return']:8.1f}"
        )

    columns = (
        Column("expert queries", lambda t: f"{t['queries']}"),
        Column("teacher steps", lambda t: f"{t['teacher_steps']} / {t['frames']}"),
        Column("learner return", lambda t: f"{t['eval_return']:.1f}"),
        Column("teacher return", lambda t: f"{t['teacher_return']:.1f}"),
    )

    def caption(self, args, seconds) -> str:
        return (
            f"Pendulum-v1, {args.episodes} x {args.horizon} steps x {args.num_envs} envs "
            f"({args.backend}); return on {args.eval_envs} fixed seeds; {seconds:.0f} s"
        )


RECIPE = Pendulum()
make_parser, main = entry_points(RECIPE)

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
