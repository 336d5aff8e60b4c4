"""The safety frontier: every algorithm's one knob swept, interventions against violations.

A fair comparison of interactive rules is a frontier, not one point: each rule has one knob
that trades teacher queries for safety. For every (algorithm, knob value, seed) of the grid
below this runs the env's protocol, and writes one CSV row: interventions and safety
violations summed over the run, the teacher's executed steps, and the final learner alone
from held-out starts. Resumable: each run writes OUT/runs/RUN/metrics.csv when it finishes
(skipped on the next call) and checkpoints after every episode (an unfinished run resumes).
Then OUT/frontier.csv (one row per run), OUT/points.csv (mean over seeds per knob value, with
``pareto``), OUT/frontier.png (interventions vs violations; the learner-alone score), and the
issue's goals as met / not met.

The grid (knob of each rule, values; ``--grid`` picks a subset, ``NAME=v1,v2`` overrides):

==================  ===========================  ============================================
algorithm           knob                          values
==================  ===========================  ============================================
dagger              p (beta_i = p^(i-1))          0.5, 0.8, 0.9, 0.95, 0.99
dropout-dagger      threshold (MC variance)       1e-4, 1e-3, 3e-3, 1e-2, 0.1
hg-dagger           gate (x the teacher's gate)   0.5, 1, 1.5, 2
safe-dagger         tau (x the action half-range) 0.05, 0.1, 0.2, 0.4
lazy-dagger         beta_h (switch-in on c(s))    0.3, 0.5, 0.7, 0.9
thrifty-dagger      alpha_h (target rate)         0.02, 0.05, 0.1, 0.2, 0.4
upms-ne             k                             10, 30, 100, 300, 1000
upms-cal            quantile q                    0.5, 0.75, 0.9, 0.97
upms-cal-graded     quantile q                    0.5, 0.75, 0.9, 0.97
upms-ne-sticky      gate (x the teacher's gate)   0.5, 1, 1.5, 2
upms-conformal      tau (x the action half-range) 0.1, 0.2, 0.4, 0.8
upms-conformal-rs   tau (x the action half-range) 0.1, 0.2, 0.4, 0.8
upms-risk           risk_level (1 - Q)            0.2, 0.35, 0.5, 0.8
==================  ===========================  ============================================

``--params KEY=VALUE,...`` passes parameters to every rule of the grid that takes all of them
(the others run as they are), e.g. ``--params audit=0.1`` labels a random tenth of the
conformal rules' learner-driven steps (:mod:`~torchrl_upms.mixing.conformal_audit`) and adds
their coverage on the learner's own states (``conformal_audit_coverage``) to every row;
``--params release_on_gate=true`` ends the sticky tail past the teacher's gate.

``--late-teacher`` gives the lane envs' teacher a person's flaws (issue 11's ``HumanFlaws()``:
0.3 s to react, :class:`~torchrl_upms.human.SimulatedHuman`).

``NAME@G`` runs a rule with the teacher's gate at ``G`` times its distance (a rule's own knob
and a looser takeover together, e.g. ``upms-conformal@2=0.4,0.8``); its rows are labelled
``NAME@gateG``. ``--jobs N`` runs N runs at a time in processes of their own (the runs are
independent; each one's numbers are the same as alone).

Envs and protocols: ``lane`` (LaneFollowingEnv, udem1, camera or ``--obs state``; 10 x 512,
one robot) and ``duckietown`` (the real simulator, same protocol) evaluate the final learner
for a full lap (1536 steps) from 4 held-out starts; ``pendulum`` (one env, 10 x 1000 steps,
imitation's query budget) scores the learner's return on 8 fixed starts; ``car-racing`` (10 x
1000, 64x64 frames) on 3 fixed tracks.

    python benchmarks/frontier.py --env lane --obs state --seeds 3
    python benchmarks/frontier.py --env pendulum --seeds 3
    python benchmarks/frontier.py --env duckietown --grid upms-cal=0.75,hg-dagger=1 --seeds 3
    python benchmarks/frontier.py --env lane --obs state --grid "upms-risk@2" --jobs 2
"""

from __future__ import annotations

import argparse
import concurrent.futures
import copy
import csv
import functools
import json
import multiprocessing
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flag_types import parse_params
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.contracts import draw_start_poses
from torchrl_upms.envs.duckietown import EVAL_LAP_STEPS
from torchrl_upms.human import HumanFlaws, SimulatedHuman, env_frame_rate
from torchrl_upms.modules.explorers import make_explorer
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.algorithms import REGISTRY, init_params, make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer

GRID: dict[str, tuple[str, tuple[float, ...]]] = {
    "dagger": ("p", (0.5, 0.8, 0.9, 0.95, 0.99)),
    "dropout-dagger": ("threshold", (1e-4, 1e-3, 3e-3, 1e-2, 0.1)),
    "hg-dagger": ("gate", (0.5, 1.0, 1.5, 2.0)),
    "safe-dagger": ("tau", (0.05, 0.1, 0.2, 0.4)),
    "lazy-dagger": ("beta_h", (0.3, 0.5, 0.7, 0.9)),
    "thrifty-dagger": ("alpha_h", (0.02, 0.05, 0.1, 0.2, 0.4)),
    "upms-ne": ("k", (10.0, 30.0, 100.0, 300.0, 1000.0)),
    "upms-cal": ("quantile", (0.5, 0.75, 0.9, 0.97)),
    "upms-cal-graded": ("quantile", (0.5, 0.75, 0.9, 0.97)),
    "upms-ne-sticky": ("gate", (0.5, 1.0, 1.5, 2.0)),
    "upms-conformal": ("tau", (0.1, 0.2, 0.4, 0.8)),
    "upms-conformal-rs": ("tau", (0.1, 0.2, 0.4, 0.8)),
    "upms-risk": ("risk_level", (0.2, 0.35, 0.5, 0.8)),
}
RISK_TAU = 1.0  # upms-risk's tau, in action half-ranges
UPMS_FAMILY = (
    "upms-ne",
    "upms-cal",
    "upms-cal-graded",
    "upms-ne-sticky",
    "upms-conformal",
    "upms-conformal-rs",
    "upms-risk",
)


# ------------------------------------------------------------------ the envs
def base_name(label: str) -> str:
    """The registry name of a row's algorithm label (``NAME@gateG`` -> ``NAME``)."""
    return label.split("@", 1)[0]


def in_family(label: str) -> bool:
    return base_name(label) in UPMS_FAMILY


def _ratio_above(ratio, scale: float, tensordict):
    return ratio(tensordict) > scale


def gate_scaled(teacher, scale: float):
    """The teacher with its gate moved to ``scale`` times its distance (HG-DAgger's knob)."""
    if scale == 1.0:
        return teacher
    scaled = copy.copy(teacher)
    scaled.should_intervene = functools.partial(_ratio_above, teacher.gate_ratio, scale)
    return scaled


@dataclass
class Recipe:
    """One env's protocol: how to build a run, and the learner-alone score."""

    make_env: Callable[[int], object]
    make_teacher: Callable[[], object]
    make_learner: Callable[[], object]
    score: Callable[[object], dict]
    action_range: float  # the mean half-range of the action (SafeDAgger's tau unit)
    trainer_kwargs: dict


def lane_recipe(kind: str, obs: str, map_name: str = "udem1") -> Recipe:
    from torchrl_upms.envs import LaneEvalMetrics, load_map
    from torchrl_upms.envs.lane.signals import STATE_DIM
    from torchrl_upms.envs.make import make_env, make_teacher
    from torchrl_upms.modules.models import make_camera_learner, make_state_learner

    laps = LaneEvalMetrics(load_map(map_name))

    def score(learner) -> dict:
        # A fresh env per run: the simulator carries state between rollouts (a second
        # evaluation of the same learner from the same starts on one env differs).
        eval_env = make_env(kind, map_name, num_envs=4, obs=obs, seed=10_000)
        poses = draw_start_poses(eval_env, 1234 + 100_000)  # the trainer's held-out starts
        try:
            return evaluate(
                learner, eval_env, horizon=EVAL_LAP_STEPS, start_poses=poses, metrics=laps
            )
        finally:
            eval_env.close()

    return Recipe(
        make_env=lambda seed: make_env(kind, map_name, obs=obs, seed=seed),
        make_teacher=lambda: make_teacher(kind, map_name),
        make_learner=(lambda: make_camera_learner())
        if obs == "camera"
        else (lambda: make_state_learner(STATE_DIM)),
        score=score,
        action_range=1.0,
        trainer_kwargs={"episodes": 10, "horizon": 512, "epochs": 10},
    )


def pendulum_recipe() -> Recipe:
    from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
    from torchrl_upms.modules.models import make_state_learner

    eval_env = make_pendulum_env(num_envs=8)

    def score(learner) -> dict:
        return evaluate(learner, eval_env, horizon=200, seed=100_000)

    def make_env(seed):
        env = make_pendulum_env()
        env.set_seed(seed)
        return env

    return Recipe(
        make_env=make_env,
        make_teacher=lambda: make_pendulum_teacher(sticky=True),
        make_learner=lambda: make_state_learner(3, action_dim=1, hidden=(128, 128)),
        score=score,
        action_range=2.0,
        trainer_kwargs={
            "episodes": 10,
            "horizon": 1000,
            "epochs": 10,
            "batch_size": 64,
            "explorer": "gaussian",
            "adam": 1e-3,
        },
    )


def car_racing_recipe() -> Recipe:
    from torchrl_upms.envs.car_racing import make_car_racing_env, make_car_racing_teacher
    from torchrl_upms.modules.models import make_camera_learner

    eval_env = make_car_racing_env((64, 64), max_episode_steps=1000)

    def score(learner) -> dict:
        runs = [evaluate(learner, eval_env, horizon=1000, seed=100_000 + i) for i in range(3)]
        return {k: sum(r[k] for r in runs) / 3 for k in ("eval_return", "eval_out_of_bounds")}

    def make_env(seed):
        env = make_car_racing_env((64, 64), max_episode_steps=1000)
        env.set_seed(seed)
        return env

    return Recipe(
        make_env=make_env,
        make_teacher=lambda: make_car_racing_teacher(sticky=True),
        make_learner=lambda: make_camera_learner((64, 64), action_dim=3),
        score=score,
        action_range=(1.0 + 0.5 + 0.5) / 3,  # steer [-1, 1], gas and brake [0, 1]
        trainer_kwargs={
            "episodes": 10,
            "horizon": 1000,
            "epochs": 5,
            "batch_size": 64,
            "explorer": "gaussian",
            "adam": 1e-3,
        },
    )


def make_recipe(args) -> Recipe:
    if args.env in ("lane", "duckietown"):
        return lane_recipe(args.env, args.obs)
    return pendulum_recipe() if args.env == "pendulum" else car_racing_recipe()


# ------------------------------------------------------------------- one run
def knob_params(name: str, knob: str, value: float, recipe: Recipe) -> dict:
    """The algorithm's overrides for one grid value (HG-DAgger's gate is the teacher's)."""
    if knob == "gate":
        return {}
    if knob == "tau":
        return {"tau": value * recipe.action_range}
    if name == "upms-risk":  # its interval at one action half-range; the risk level swept
        return {knob: value, "tau": RISK_TAU * recipe.action_range}
    return {knob: value}


def rule_params(name: str, params: dict) -> dict:
    """``params`` where the rule ``name`` takes every one of them, else none."""
    return params if set(params) <= init_params(REGISTRY[name].policy_cls) else {}


def run_one(
    recipe: Recipe,
    name: str,
    knob: str,
    value: float,
    seed: int,
    run_dir: Path,
    gate: float = 1.0,
    params: dict | None = None,
    late: bool = False,
):
    kwargs = dict(recipe.trainer_kwargs)
    lr = kwargs.pop("adam", None)
    torch.manual_seed(seed)
    learner = recipe.make_learner()
    teacher = recipe.make_teacher()
    if knob == "gate":
        teacher = gate_scaled(teacher, value)
    if gate != 1.0:
        teacher = gate_scaled(teacher, gate)
    extra = rule_params(name, params or {})
    algorithm = make_algorithm(name, **knob_params(name, knob, value, recipe), **extra)
    env = recipe.make_env(seed)
    if late:  # the scripted teacher with a person's flaws (HumanFlaws(): 0.3 s to react)
        teacher = SimulatedHuman.from_flaws(
            teacher,
            HumanFlaws(),
            frame_rate=env_frame_rate(env),
            action_spec=env.action_spec,
            seed=seed,
        )
        env.append_transform(teacher.make_tensordict_primer())
    trainer = InteractiveTrainer(
        env,
        teacher,
        learner,
        algorithm,
        optimizer=torch.optim.Adam(learner.parameters(), lr=lr) if lr else None,
        seed=seed,
        checkpoint_dir=run_dir / "checkpoint",
        log_dir=run_dir / "logs",
        progress=False,
        **kwargs,
    )
    try:
        rows = trainer.train(resume=True)
    finally:
        trainer.close()
    rows[-1].update(recipe.score(trainer.learner))
    return rows


def summary_row(rows: list[dict], name: str, knob: str, value: float, seed: int) -> dict:
    def total(key):
        values = [r[key] for r in rows if r.get(key) not in (None, "")]
        return sum(float(v) for v in values) if values else None

    last = rows[-1]
    return {
        "algorithm": name,
        "knob": knob,
        "value": value,
        "seed": seed,
        "interventions": total("interventions"),
        "teacher_steps": total("teacher_steps"),
        "explorer_steps": total("explorer_steps"),
        "frames": total("frames"),
        "safety_violations": total("safety_violations"),
        "penalties": total("penalties"),
        **{k: last.get(k) for k in EVAL_KEYS},
        "conformal_coverage": last.get("conformal_coverage_run"),
        "conformal_labels": last.get("conformal_labels_run"),
        "conformal_audit_coverage": last.get("conformal_audit_coverage_run"),
        "conformal_audit_labels": last.get("conformal_audit_labels_run"),
        "interval_calls": total("conformal_interval_calls_episode"),
    }


EVAL_KEYS = ("eval_return", "eval_out_of_bounds", "eval_laps", "eval_lane_error")
ROW_KEYS = (
    "algorithm",
    "knob",
    "value",
    "seed",
    "interventions",
    "teacher_steps",
    "explorer_steps",
    "frames",
    "safety_violations",
    "penalties",
    *EVAL_KEYS,
    "conformal_coverage",
    "conformal_labels",
    "conformal_audit_coverage",
    "conformal_audit_labels",
    "interval_calls",
    "wall_s",
)


# ------------------------------------------------------------------- the grid
def parse_grid(spec: str) -> list[tuple[str, str, float, float]]:
    """``all`` or ``NAME[@G][=v1,v2] NAME...``: the (algorithm, knob, value, gate) points."""
    if spec == "all":
        return [(n, k, v, 1.0) for n, (k, values) in GRID.items() for v in values]
    points = []
    for part in spec.split(";"):
        for item in part.split(" "):
            if not item:
                continue
            name, _, values = item.partition("=")
            name, _, gate = name.partition("@")
            if name not in GRID:
                raise SystemExit(f"--grid: {name!r} has no knob here; known: {', '.join(GRID)}")
            knob, default = GRID[name]
            if gate and (knob == "gate" or not float(gate) > 0):
                raise SystemExit(
                    f"--grid: {item!r}: @G needs G > 0 and a rule whose knob is not the gate"
                )
            chosen = [float(v) for v in values.split(",")] if values else default
            points += [(name, knob, v, float(gate or 1.0)) for v in chosen]
    return points


def dominates(q: dict, p: dict, x: str, y: str) -> bool:
    """``q`` is no worse than ``p`` on both ``x`` and ``y`` (lower is better), better on one."""
    return q[x] <= p[x] and q[y] <= p[y] and (q[x] < p[x] or q[y] < p[y])


def pareto(points: list[dict], x: str, y: str) -> list[bool]:
    """Whether each point is Pareto-optimal for minimising both ``x`` and ``y``."""
    return [not any(dominates(q, p, x, y) for q in points) for p in points]


def fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def mean_points(rows: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["algorithm"], r["knob"], float(r["value"])), []).append(r)
    points = []
    for (name, knob, value), runs in groups.items():
        point = {"algorithm": name, "knob": knob, "value": value, "seeds": len(runs)}
        for key in ("interventions", "safety_violations", *EVAL_KEYS):
            values = [float(r[key]) for r in runs if r.get(key) not in (None, "", "None")]
            point[key] = sum(values) / len(values) if values else None
            point[f"{key}_max"] = max(values) if values else None
        points.append(point)
    return points


def plot(points: list[dict], score_key: str, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    names = sorted({p["algorithm"] for p in points})
    for i, name in enumerate(names):
        mine = sorted((p for p in points if p["algorithm"] == name), key=lambda p: p["value"])
        style = "-o" if in_family(name) else "--s"
        color = f"C{i % 10}"
        for ax, y in zip(axes, ("safety_violations", score_key), strict=True):
            xs = [p["interventions"] for p in mine if p[y] is not None]
            ys = [p[y] for p in mine if p[y] is not None]
            if not xs:
                continue
            ax.plot(xs, ys, style, color=color, label=name, alpha=0.8)
            for p in mine:
                if p[y] is not None and p.get(f"pareto_{y}"):
                    ax.plot(p["interventions"], p[y], "*", color="k", markersize=13, zorder=5)
    axes[0].set_yscale("symlog", linthresh=1.0)  # 0-2 violations readable beside tens
    axes[0].set_ylabel("safety violations per run (mean over seeds; symlog)")
    axes[1].set_ylabel(f"learner alone: {score_key}")
    for ax in axes:
        ax.set_xlabel("interventions (teacher queries) per run")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{title}: frontier (black stars: Pareto-optimal)")
    axes[1].set_title("the final learner, held-out starts")
    axes[1].legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_point(args: dict, label, knob, value, gate, seed, run_dir, recipe=None) -> dict:
    """One run of the grid, its rows written under ``run_dir``; its summary row. In a worker
    process the recipe is made again from the command line's ``args``."""
    if recipe is None:
        if args["threads"]:
            torch.set_num_threads(args["threads"])
        recipe = make_recipe(argparse.Namespace(**args))
        if args["episodes"]:
            recipe.trainer_kwargs["episodes"] = args["episodes"]
    started = time.time()
    params = parse_params(args.get("params") or "")
    late = bool(args.get("late_teacher"))
    rows = run_one(recipe, base_name(label), knob, value, seed, run_dir, gate, params, late)
    write_metrics_csv(rows, run_dir / "metrics.csv")
    row = summary_row(rows, label, knob, value, seed)
    row["wall_s"] = round(time.time() - started, 1)
    (run_dir / "summary.json").write_text(json.dumps(row))
    return row


def announce(row: dict) -> None:
    print(
        f"{row['algorithm']} {row['knob']}={row['value']:g} seed {row['seed']}: "
        f"{row['interventions']:.0f} interventions, {row['safety_violations']} violations, "
        f"eval {row['eval_return']}, {row['wall_s']:.0f} s",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--env", default="lane", choices=["lane", "duckietown", "pendulum", "car-racing"]
    )
    parser.add_argument("--obs", default="camera", choices=["camera", "state"], help="lane envs")
    parser.add_argument("--grid", default="all", help="'all' or 'NAME[=v1,v2] NAME ...'")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--episodes", type=int, default=None, help="override the protocol")
    parser.add_argument("--out", default=None, help="default: runs/frontier_ENV[_OBS]")
    parser.add_argument("--report-only", action="store_true", help="no new run: tables and plot")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (processes)")
    parser.add_argument(
        "--params", default="", help="KEY=VALUE,... for every rule that takes them all"
    )
    parser.add_argument(
        "--late-teacher",
        action="store_true",
        help="the teacher with a person's flaws (HumanFlaws(): 0.3 s reaction), lane envs",
    )
    args = parser.parse_args()
    check_params(parser, args)
    if args.late_teacher and args.env not in ("lane", "duckietown"):
        parser.error("--late-teacher: the lane envs only (their teacher is a gated script)")
    keep_freed_memory()  # reuse freed activations (no page faults per step)
    if args.threads:
        torch.set_num_threads(args.threads)
    suffix = f"_{args.obs}" if args.env in ("lane", "duckietown") else ""
    out = Path(args.out or f"runs/frontier_{args.env.replace('-', '_')}{suffix}")
    points = parse_grid(args.grid)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    recipe = None if args.report_only else make_recipe(args)
    if recipe is not None and args.episodes:
        recipe.trainer_kwargs["episodes"] = args.episodes
    todo = []
    for name, knob, value, gate in points:
        label = name if gate == 1.0 else f"{name}@gate{gate:g}"
        for seed in seeds:
            run_dir = out / "runs" / f"{label}-{knob}{value:g}-seed{seed}"
            if (run_dir / "summary.json").exists() or recipe is None:
                continue
            todo.append((vars(args), label, knob, value, gate, seed, run_dir))
    if args.jobs > 1 and len(todo) > 1:
        context = multiprocessing.get_context("spawn")  # a fresh interpreter per worker
        with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
            for row in pool.map(run_point, *zip(*todo, strict=True)):
                announce(row)
    else:
        for job in todo:
            announce(run_point(*job, recipe=recipe))
    report(out, args.env)


def check_params(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (before any run or file) where ``--params`` cannot work: a malformed
    item, a rule that takes only some of them, a bad value (each rule's policy built once on
    the recipe's env)."""
    try:
        params = parse_params(args.params)
    except ValueError as error:
        parser.error(f"--params: {error}")
    if not params:
        return
    recipe, env = make_recipe(args), None
    for name in dict.fromkeys(point[0] for point in parse_grid(args.grid)):
        if not set(params) & init_params(REGISTRY[name].policy_cls):
            continue
        if not rule_params(name, params):
            parser.error(f"--params: {name} takes only some of {sorted(params)}")
        env = env or recipe.make_env(0)
        algorithm = make_algorithm(name, **rule_params(name, params))
        explorer = make_explorer("uniform", env.action_spec) if algorithm.explorer else None
        try:
            algorithm.make_policy(
                recipe.make_teacher(),
                recipe.make_learner(),
                explorer,
                observation_spec=env.observation_spec_unbatched,
                action_spec=env.full_action_spec_unbatched[env.action_key],
            )
        except (TypeError, ValueError) as error:
            parser.error(f"--params: {name}: {error}")
    if env is not None:
        env.close()


def report(out: Path, env: str) -> None:
    rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*/summary.json"))]
    if not rows:
        print("no finished run yet")
        return
    with open(out / "frontier.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=ROW_KEYS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    points = mean_points(rows)
    score_key = "eval_laps" if env in ("lane", "duckietown") else "eval_return"
    has_violations = any(p["safety_violations"] is not None for p in points)
    if has_violations:
        for p, flag in zip(
            points, pareto(points, "interventions", "safety_violations"), strict=True
        ):
            p["pareto_safety_violations"] = flag
    scored = [p for p in points if p[score_key] is not None]
    negated = [{**p, "neg": -p[score_key]} for p in scored]
    for p, flag in zip(scored, pareto(negated, "interventions", "neg"), strict=True):
        p[f"pareto_{score_key}"] = flag
    keys_out = sorted({k for p in points for k in p}, key=lambda k: (k not in ROW_KEYS, k))
    with open(out / "points.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys_out)
        writer.writeheader()
        writer.writerows(sorted(points, key=lambda p: (p["algorithm"], p["value"])))
    plot(points, score_key, out / "frontier.png", env)
    print(
        f"\n{'algorithm':>16} {'knob':>10} {'value':>7} {'seeds':>5} {'interv.':>8} "
        f"{'viol.':>6} {'max':>5} {score_key:>12} pareto"
    )
    for p in sorted(points, key=lambda p: (p["algorithm"], p["value"])):
        flag = "pareto_safety_violations" if has_violations else f"pareto_{score_key}"
        print(
            f"{p['algorithm']:>16} {p['knob']:>10} {p['value']:>7g} {p['seeds']:>5} "
            f"{p['interventions']:>8.0f} {fmt(p['safety_violations'], '6.2f'):>6} "
            f"{fmt(p['safety_violations_max'], '5.0f'):>5} {fmt(p[score_key], '12.3f'):>12} "
            f"{'*' if p.get(flag) else ''}"
        )
    if has_violations:
        dominance(points)
    print(f"\nwrote {out / 'frontier.csv'}, {out / 'points.csv'} and {out / 'frontier.png'}")


def dominance(points: list[dict]) -> None:
    """Which baseline points dominate the best UPMS-family points (fewer of both)."""
    family = [p for p in points if in_family(p["algorithm"])]
    others = [p for p in points if not in_family(p["algorithm"])]
    flags = pareto(family, "interventions", "safety_violations")
    front = [p for p, flag in zip(family, flags, strict=True) if flag]
    print("\nUPMS-family Pareto points and the baseline points that dominate them:")
    for p in sorted(front, key=lambda p: p["interventions"]):
        beaten = [q for q in others if dominates(q, p, "interventions", "safety_violations")]
        names = ", ".join(f"{q['algorithm']} {q['knob']}={q['value']:g}" for q in beaten) or "none"
        print(
            f"  {p['algorithm']} {p['knob']}={p['value']:g} ({p['interventions']:.0f}, "
            f"{p['safety_violations']:.2f}): dominated by {names}"
        )


if __name__ == "__main__":
    main()
