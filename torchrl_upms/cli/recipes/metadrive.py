"""Safe interactive imitation learning on MetaDrive's SafeMetaDriveEnv, the field's protocol.

The train split is 50 maps from scenario seed 100 with traffic 0.06; the teacher is MetaDrive's
own PPO expert, read from the observation, taking over by EGPO's rule (the learner's action
less likely than ``1 - free_level`` under the expert's Gaussian); a safety violation is a step
of native cost (a crash or out of road). After each run the learner alone drives each of the
50 unseen test maps (from seed 1000, horizon 1500) once: the test success rate (arrived) and
episodic cost of HACO's and PVP's tables (EGPO's are on its own split). The default budget is
10 episodes x 750 steps x 4 envs = 30k env steps (HACO's hour). The simulator's semantics are
flags: ``--static-traffic-object`` (default true, MetaDrive 0.4.3's) and ``--out-of-road``
(default protocol, HACO's and PVP's test). HG-DAgger as HACO runs it (a warm start, rounds, a
new ensemble fitted from scratch each round) is ``--learner ensemble --teacher-episodes N
--refit scratch`` with the trainer's ``--fit-every``, ``--epochs`` and ``--batch-size``. Prints
per algorithm the takeover steps and rate, the training safety cost, and the test numbers
beside the expert's own; writes OUT/metrics.csv,
OUT/test_maps.json (the numbers and every test episode) and each run's folder
OUT/checkpoints/<algorithm>-seed<seed>/. Needs the ``metadrive`` extra; runs offline (state
observations need no assets).

    torchrl-upms train metadrive                                 # UPMS, 30k env steps
    torchrl-upms train metadrive --algorithm hg-dagger,upms-ne --seed 1
    torchrl-upms train metadrive --episodes 2 --horizon 100 --test-maps 5   # a short look
    torchrl-upms train metadrive --static-traffic-object false   # pushable objects (0.2.x)
    torchrl-upms train metadrive --algorithm hg-dagger --learner ensemble --teacher-episodes 6 \
        --refit scratch --epochs 50 --batch-size 256    # HG-DAgger as HACO runs it, in 30k steps
    torchrl-upms teach --env metadrive                           # drive it yourself
"""

from __future__ import annotations

import json
import time

from torchrl_upms import keys
from torchrl_upms.cli.flag_types import POSITIVE_INT, Number
from torchrl_upms.cli.training_recipe import TrainingRecipe, entry_points
from torchrl_upms.envs.metadrive import OUT_OF_ROAD_RULES, SPLITS, STATIC_TRAFFIC_OBJECT
from torchrl_upms.envs.metadrive_eval import evaluate_on_maps, summarize
from torchrl_upms.envs.metadrive_expert import FREE_LEVEL, OBS_DIM, make_metadrive_teacher
from torchrl_upms.record.reports import Column
from torchrl_upms.run_spec import EvaluationSpec, Recipe

ENV = "torchrl_upms.envs.metadrive.make_metadrive_env"
FREE_LEVEL_FLAG = Number(float, low=0, high=1, high_open=True)  # EGPO's level, in [0, 1)
MEMBERS_FLAG = Number(int, low=2)  # an ensemble has two members at least
LEARNERS = {  # --learner: the factory of the run's learner recipe (config.json)
    "mc-dropout": "torchrl_upms.modules.models.make_state_learner",
    "ensemble": "torchrl_upms.modules.models.make_ensemble_learner",
}
TEST_MAPS_FLAG = Number(int, low=0, high=SPLITS["test"][1])  # 0: no test


def simulator_semantics(args) -> dict:
    """The simulator's semantics the flags name, as arguments of the env factory
    (:func:`~torchrl_upms.envs.metadrive.make_metadrive_env`), for training and the test maps
    alike."""
    return dict(
        static_traffic_object=args.static_traffic_object == "true", out_of_road=args.out_of_road
    )


def test_column(header: str, number: str) -> Column:
    """A column of the protocol's test numbers (``test_<number>``; ``-`` where none)."""
    key = f"test_{number}"
    return Column(header, lambda t: f"{t[key]:.2f}" if key in t else "-")


class MetaDrive(TrainingRecipe):
    name, doc, progress, backend_flags = "metadrive", __doc__ or "", True, False
    # reset_seeds="run": the simulator seeded once per run, as the stored table (benchmarks/
    # metadrive) was made; "episode" gives every rule the same maps per episode.
    defaults = dict(episodes=10, horizon=750, epochs=5, batch_size=64, reset_seeds="run")

    def add_flags(self, parser) -> None:
        parser.add_argument(
            "--num-envs", type=POSITIVE_INT, default=4, help="MetaDrive worker processes"
        )
        parser.add_argument(
            "--free-level",
            type=FREE_LEVEL_FLAG,
            default=FREE_LEVEL,
            help="EGPO's takeover level in [0, 1): the expert takes over below 1 - it",
        )
        parser.add_argument(
            "--test-maps",
            type=TEST_MAPS_FLAG,
            default=SPLITS["test"][1],
            help=f"unseen test maps driven once each (0 to {SPLITS['test'][1]}; 0: no test)",
        )
        parser.add_argument(
            "--eval-workers", type=POSITIVE_INT, default=2, help="processes driving the test maps"
        )
        parser.add_argument(
            "--no-expert-test",
            action="store_true",
            help="do not drive the test maps with the expert (its score is the ceiling)",
        )
        parser.add_argument(
            "--static-traffic-object",
            choices=("true", "false"),
            default="true" if STATIC_TRAFFIC_OBJECT else "false",
            help="MetaDrive's static_traffic_object: true (MetaDrive 0.4.3's default, the "
            "stored table's): cones and triangles do not move and every contact step costs 1; "
            "false: pushable, as in the MetaDrive 0.2.x that HACO and EGPO pin",
        )
        parser.add_argument(
            "--out-of-road",
            choices=OUT_OF_ROAD_RULES,
            default="protocol",
            help="the out-of-road test: protocol (HACO's and PVP's: off the lane, the sidewalk "
            "or the route) or route (EGPO's: off the route only)",
        )
        parser.add_argument(
            "--learner",
            choices=tuple(LEARNERS),
            default="mc-dropout",
            help="mc-dropout (an MLP of 256 x 256 with MC dropout, the table's) or ensemble "
            "(HACO's HG-DAgger learner: --members MLPs of 256 x 256, their mean action)",
        )
        parser.add_argument(
            "--members",
            type=MEMBERS_FLAG,
            default=5,
            help="the ensemble's size (--learner ensemble)",
        )

    def spec(self, args, algorithm, seed, out):
        # A factory from an importable module: ParallelEnv's workers build their own simulators.
        semantics = simulator_semantics(args)  # --static-traffic-object, --out-of-road
        env = Recipe(ENV, {"split": "train", "num_envs": args.num_envs, **semantics})
        members = {"members": args.members} if args.learner == "ensemble" else {}
        learner = {"obs_dim": OBS_DIM, "action_dim": 2, "hidden": (256, 256), **members}
        teacher = Recipe(
            "torchrl_upms.envs.metadrive_expert.make_metadrive_teacher",
            {"free_level": args.free_level},
        )
        test = EvaluationSpec(  # one test rollout (torchrl-upms eval); the recipe drives them all
            Recipe(ENV, {"split": "test", **semantics}), SPLITS["test"][2], [SPLITS["test"][0]]
        )
        return self.common(
            args,
            algorithm,
            seed,
            out,
            env=env,
            learner=Recipe(LEARNERS[args.learner], learner),
            teacher=self.teacher(
                args,
                teacher,
                mapping="metadrive",
                person_env={"num_envs": 1, "render_mode": "rgb_array"},  # one simulator, drawn
            ),
            explorer="gaussian",
            evaluation=test,
        )

    def test_score(self, actor, args, name: str, action_key=keys.LEARNER_ACTION) -> dict:
        """The protocol's test of ``actor`` alone (``test_*``: success rate, episodic cost,
        ...); the maps' own rows go to ``OUT/test_maps.json``'s ``maps[name]``."""
        rows = evaluate_on_maps(
            actor,
            num_maps=args.test_maps,
            workers=args.eval_workers,
            action_key=action_key,
            env_config=simulator_semantics(args),
        )
        self.per_map[name] = rows
        return {f"test_{key}": value for key, value in summarize(rows).items()}

    def begin(self, args, out) -> None:
        super().begin(args, out)
        self.expert: dict = {}
        self.per_map: dict[str, list[dict]] = {}  # each test episode: OUT/test_maps.json "maps"
        self.summary: list[tuple[str, dict]] = []  # each run's totals: test_maps.json "runs"
        if args.test_maps > 0 and not args.no_expert_test:  # the ceiling: the expert alone
            expert = make_metadrive_teacher(always=True)
            self.expert = self.test_score(expert, args, "expert", keys.TEACHER_ACTION)
        self.clock = time.time()

    def score(self, args, spec, learner) -> dict:
        self.wall = time.time() - self.clock  # the run's training
        name = spec.algorithm.name
        return self.test_score(learner, args, name) if args.test_maps > 0 else {}

    def totals(self, args, rows, scores) -> dict:
        frames, taken = sum(r["frames"] for r in rows), sum(r["teacher_steps"] for r in rows)
        totals = dict(
            frames=frames,
            takeover_steps=taken,
            takeover_rate=taken / max(frames, 1),
            training_cost=sum(r["safety_violations"] for r in rows),
            train_wall_s=self.wall,
            **scores,
        )
        self.clock = time.time()  # the next run's training starts
        return totals

    def line(self, args, name, t) -> str:
        test = ""
        if "test_success_rate" in t:
            test = (
                f"; test success {t['test_success_rate']:.2f}, cost {t['test_episodic_cost']:.2f}"
            )
        return (
            f"{name:>16}: {t['takeover_steps']:6d} takeover steps of {t['frames']} "
            f"({100 * t['takeover_rate']:.1f}%), training cost {t['training_cost']}{test}"
        )

    columns = (
        Column(
            "takeover steps",
            lambda t: f"{t['takeover_steps']} / {t['frames']}" if "frames" in t else "-",
        ),
        Column("takeover rate", lambda t: f"{t['takeover_rate']:.3f}" if "frames" in t else "-"),
        Column("training cost", lambda t: f"{t['training_cost']}" if "frames" in t else "-"),
        test_column("test success", "success_rate"),
        test_column("test cost", "episodic_cost"),
        test_column("route completion", "route_completion"),
        Column(
            "train wall (s)", lambda t: f"{t['train_wall_s']:.0f}" if "train_wall_s" in t else "-"
        ),
    )

    def extra_rows(self, args) -> list:
        return [("expert (ceiling)", self.expert)] if self.expert else []

    def caption(self, args, seconds) -> str:
        return (
            f"SafeMetaDriveEnv, {args.episodes} x {args.horizon} steps x {args.num_envs} envs, "
            f"seed {args.seed}; {args.test_maps} test maps"
        )

    def written(self, out) -> str:
        return f"{out / 'metrics.csv'} and {out / 'test_maps.json'}"

    def finish(self, args, out, rows, seconds) -> None:
        maps = {"expert": self.expert, "runs": dict(self.summary), "maps": self.per_map}
        (out / "test_maps.json").write_text(json.dumps(maps, indent=1) + "\n")
        super().finish(args, out, rows, seconds)


RECIPE = MetaDrive()
make_parser, main = entry_points(RECIPE)

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
