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

import argparse
import functools
import json
import time
from pathlib import Path

import torch

from torchrl_upms import keys
from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flag_types import ALGORITHMS, POSITIVE_FLOAT, POSITIVE_INT, Number
from torchrl_upms.cli.flags import (
    add_flags,
    algorithms_flag,
    check_demonstration_flags,
    command_parser,
    torchrl_messages,
)
from torchrl_upms.cli.run_checks import check_run_folders
from torchrl_upms.cli.run_folder import finish_run, run_folder, train_recipe
from torchrl_upms.cli.teaching import Teaching, add_recipe_flags, check_teacher_flags
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.data.learner_io import LEARNER_FACTORIES
from torchrl_upms.data.recipes import build, recipe
from torchrl_upms.envs.metadrive import (
    OUT_OF_ROAD_RULES,
    SPLITS,
    STATIC_TRAFFIC_OBJECT,
    make_metadrive_env,
)
from torchrl_upms.envs.metadrive_eval import evaluate_on_maps, summarize
from torchrl_upms.envs.metadrive_expert import FREE_LEVEL, OBS_DIM, make_metadrive_teacher
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.algorithms import algorithm_names

TEST_NUMBERS = ("success_rate", "episodic_cost", "route_completion")


def test_score(
    actor, args, per_map: dict, name: str, action_key=keys.LEARNER_ACTION
) -> dict[str, float]:
    """The protocol's test of ``actor`` alone (``test_*``: success rate, episodic cost, ...);
    the maps' own rows go to ``per_map[name]``."""
    rows = evaluate_on_maps(
        actor,
        num_maps=args.test_maps,
        workers=args.eval_workers,
        action_key=action_key,
        env_config=simulator_semantics(args),
    )
    per_map[name] = rows
    return {f"test_{name}": value for name, value in summarize(rows).items()}


def simulator_semantics(args: argparse.Namespace) -> dict:
    """The simulator's semantics the flags name, as arguments of the env factory
    (:func:`~torchrl_upms.envs.metadrive.make_metadrive_env`), for training and the test maps
    alike."""
    return dict(
        static_traffic_object=args.static_traffic_object == "true", out_of_road=args.out_of_road
    )


FREE_LEVEL_FLAG = Number(float, low=0, high=1, high_open=True)  # EGPO's level, in [0, 1)
MEMBERS_FLAG = Number(int, low=2)  # an ensemble has two members at least
LEARNERS = {  # --learner: the factory of the run's learner recipe (config.json)
    "mc-dropout": "torchrl_upms.modules.models.make_state_learner",
    "ensemble": "torchrl_upms.modules.models.make_ensemble_learner",
}
TEST_MAPS_FLAG = Number(int, low=0, high=SPLITS["test"][1])  # 0: no test


def make_parser(prog: str | None = None, defaults: dict | None = None) -> argparse.ArgumentParser:
    """The recipe's parser (``defaults``: e.g. a human teacher's)."""
    parser = command_parser(prog, __doc__)
    parser.add_argument(
        "--algorithm",
        default="upms",
        type=ALGORITHMS,
        help=f"one of {algorithm_names()}, a comma-separated list, or 'all'",
    )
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
        help="MetaDrive's static_traffic_object: true (MetaDrive 0.4.3's default, the stored "
        "table's): cones and triangles do not move and every contact step costs 1; false: "
        "pushable, as in the MetaDrive 0.2.x that HACO and EGPO pin",
    )
    parser.add_argument(
        "--out-of-road",
        choices=OUT_OF_ROAD_RULES,
        default="protocol",
        help="the out-of-road test: protocol (HACO's and PVP's: off the lane, the sidewalk or "
        "the route) or route (EGPO's: off the route only)",
    )
    parser.add_argument(
        "--learner",
        choices=tuple(LEARNERS),
        default="mc-dropout",
        help="mc-dropout (an MLP of 256 x 256 with MC dropout, the table's) or ensemble (HACO's "
        "HG-DAgger learner: --members MLPs of 256 x 256, their mean action)",
    )
    parser.add_argument(
        "--members", type=MEMBERS_FLAG, default=5, help="the ensemble's size (--learner ensemble)"
    )
    parser.add_argument("--lr", type=POSITIVE_FLOAT, default=1e-3, help="Adam's learning rate")
    parser.add_argument("--out", default="runs/metadrive", help="the output folder")
    add_flags(parser, TrainerConfig, skip=("checkpoint_dir", "log_dir"))  # the shared flags
    # reset_seeds="run": the simulator seeded once per run, as the stored table (benchmarks/
    # metadrive) was made; "episode" gives every rule the same maps per episode.
    parser.set_defaults(episodes=10, horizon=750, epochs=5, batch_size=64, reset_seeds="run")
    # The simulators run in --num-envs processes already: this process steps them.
    parser.set_defaults(**vars(BackendConfig()))
    add_recipe_flags(parser, defaults, progress=True)  # --teacher, --demos, output
    return parser


def main(
    argv: list[str] | None = None, *, prog: str | None = None, defaults: dict | None = None
) -> None:
    """The recipe (``argv``: default ``sys.argv[1:]``; ``defaults``: e.g. a human teacher's)."""
    parser = make_parser(prog, defaults)
    args = parser.parse_args(argv)
    check_demonstration_flags(parser, args)
    check_teacher_flags(parser, args)
    algorithms = algorithms_flag(parser, args.algorithm)  # unknown or empty: exit 2
    check_run_folders(parser, args, algorithms, [args.seed])
    with torchrl_messages(args.verbose):
        run(args, algorithms, prog)


def run(args: argparse.Namespace, algorithms: list[str], prog: str | None) -> None:
    """Every algorithm's run of the parsed flags, then the summary and the outputs."""
    keep_freed_memory()  # reuse freed activations (no page faults per step)
    torch.set_num_threads(args.threads)  # the MetaDrive workers take the other cores
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------------ envs
    # A factory from an importable module: ParallelEnv's workers build their own simulators.
    semantics = simulator_semantics(args)  # --static-traffic-object, --out-of-road
    env_spec = recipe(
        "torchrl_upms.envs.metadrive.make_metadrive_env",
        split="train",
        num_envs=args.num_envs,
        **semantics,
    )
    env_factory = functools.partial(make_metadrive_env, **env_spec["kwargs"])
    evaluation = {  # how a saved learner is scored (torchrl-upms eval): one test rollout
        "env": recipe("torchrl_upms.envs.metadrive.make_metadrive_env", split="test", **semantics),
        "horizon": SPLITS["test"][2],
        "seeds": [SPLITS["test"][0]],
        "metrics": None,
    }
    test_maps = args.test_maps > 0

    def make_teacher():
        return make_metadrive_teacher(free_level=args.free_level)

    expert: dict[str, float] = {}
    per_map: dict[str, list[dict]] = {}  # each test episode: OUT/test_maps.json "maps"
    if test_maps and not args.no_expert_test:  # the ceiling: the expert alone, same maps
        expert = test_score(
            make_metadrive_teacher(always=True), args, per_map, "expert", keys.TEACHER_ACTION
        )

    # ------------------------------------------------------------------------ runs
    teaching = Teaching(args, out)  # the script, a person, or a simulated person
    rows: list[dict] = []
    summary: list[tuple[str, dict]] = []
    started = time.time()
    for name in algorithms:
        torch.manual_seed(args.seed)
        members = {"members": args.members} if args.learner == "ensemble" else {}
        learner_spec = recipe(
            LEARNERS[args.learner], obs_dim=OBS_DIM, action_dim=2, hidden=(256, 256), **members
        )
        learner = build(learner_spec, LEARNER_FACTORIES)
        env, teacher = env_factory, make_teacher()
        if teaching.kind != "script":  # one simulator here: a person's view and pace
            human = args.teacher == "human"
            env = make_metadrive_env(
                "train",
                num_envs=1 if human else args.num_envs,
                render_mode="rgb_array" if human else None,
                **semantics,
            )
            env.set_seed(args.seed)
            env, teacher = teaching.setup(
                env,
                teacher,
                CommandMapping.metadrive(),  # left / right: steer; up: throttle; down: brake
                run=f"{name}-seed{args.seed}",
                seed=args.seed,
                horizon=args.horizon,
            )
        run_dir = run_folder(out, f"{name}-seed{args.seed}")  # checkpoint, config.json, ...
        trainer, run_rows = train_recipe(
            env,  # a factory is made (and seeded with --seed) by the trainer; an env made
            teacher,  # here is closed after the run (one MetaDrive engine a process)
            learner,
            name,
            args,
            teaching=teaching,
            run_dir=run_dir,
            out=out,
            learner_spec=learner_spec,
            env_spec=env_spec,
            evaluation=evaluation,
            prog=prog,
            progress=args.progress,
        )
        wall = time.time() - started
        score = test_score(trainer.learner, args, per_map, name) if test_maps else {}
        run_rows[-1].update(score)
        finish_run(run_dir, run_rows)  # the run's rows (learner.pt: the trainer's)
        rows += run_rows
        frames = sum(r["frames"] for r in run_rows)
        taken = sum(r["teacher_steps"] for r in run_rows)
        totals = dict(
            frames=frames,
            takeover_steps=taken,
            takeover_rate=taken / max(frames, 1),
            training_cost=sum(r["safety_violations"] for r in run_rows),
            train_wall_s=wall,
            **score,
        )
        summary.append((name, totals))
        test = (
            f"; test success {score['test_success_rate']:.2f}, cost "
            f"{score['test_episodic_cost']:.2f}"
            if score
            else ""
        )
        rate = 100 * totals["takeover_rate"]
        print(
            f"{name:>16}: {taken:6d} takeover steps of {frames} ({rate:.1f}%), training cost "
            f"{totals['training_cost']}{test}"
        )
        started = time.time()
        if teaching.stopped:  # ESC: this run is saved; the next ones are not started
            break

    teaching.close()

    # ------------------------------------------------------------------------ outputs
    write_metrics_csv(rows, out / "metrics.csv")
    (out / "test_maps.json").write_text(
        json.dumps({"expert": expert, "runs": dict(summary), "maps": per_map}, indent=1) + "\n"
    )
    print(
        f"\nSafeMetaDriveEnv, {args.episodes} x {args.horizon} steps x {args.num_envs} envs, "
        f"seed {args.seed}; {args.test_maps} test maps\n"
    )
    print(
        "| algorithm | takeover steps | takeover rate | training cost | test success "
        "| test cost | route completion | train wall (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    lines = [*summary, *([("expert (ceiling)", expert)] if expert else [])]
    for name, t in lines:
        test = " | ".join(
            f"{t[f'test_{n}']:.2f}" if f"test_{n}" in t else "-" for n in TEST_NUMBERS
        )
        head = (
            f"{t['takeover_steps']} / {t['frames']} | {t['takeover_rate']:.3f} | "
            f"{t['training_cost']}"
            if "frames" in t
            else "- | - | -"
        )
        seconds = f"{t['train_wall_s']:.0f}" if "train_wall_s" in t else "-"
        print(f"| {name} | {head} | {test} | {seconds} |")
    print(f"\nwrote {out / 'metrics.csv'} and {out / 'test_maps.json'}")


if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
