"""Fleet teaching, the protocol (issue 24): return on human effort per priority and per M.

Fleet-DAgger's settings (Hoque et al., CoRL 2022: N = 100 robots, M = 10 teachers, ``t_T = 5``,
``t_R = 5``) on the batched envs of this library: one shared learner, one mixing rule for every
priority (``--algorithm``, default ``upms-risk``: it has every signal a priority reads, the UPMS
weights, the conformal ``U_L`` and a safety critic, so C.U.R. runs with its R and
Fleet-ThriftyDAgger with its risk term), the priorities of the registry, M swept, seeds. Each
run is the trainer's protocol (episode 0 the teachers' demonstrations, then
``--episodes - 1`` mixed episodes, the learner trained after each); its rows and a summary
land in ``OUT/runs/NAME/``, so a stopped sweep resumes where it was (finished runs are
skipped; ``--seeds 6`` after ``--seeds 3`` adds seeds 3-5). Then ``OUT/summary.csv``,
``OUT/table.md`` (mean, standard deviation and median over seeds) and ``OUT/fleet.png``: ROHE
against M, and violations against human actions. Envs: ``lane`` (state, N = 100),
``lane-camera`` (N = 64, the CNN learner), ``pendulum`` (N = 100).

    python benchmarks/fleet_sweep.py --env lane --jobs 2                       # the sweep
    python benchmarks/fleet_sweep.py --env pendulum --teachers 10 --jobs 2
    python benchmarks/fleet_sweep.py --env lane --report-only                  # tables, plots
    python benchmarks/fleet_sweep.py --env pendulum --priorities upms --teachers 10 --seeds 1 \
        --ray 2 --out runs/fleet_pendulum_ray        # the robots in 2 Ray actors: same counts

ROHE (:func:`~torchrl_upms.fleet.rohe`) needs a reward of one sign: Pendulum's is a cost in
``[-16.27, 0]``, so for it the table's ROHE is computed on ``1 + r / 16.27`` (in ``[0, 1]``: 1
upright and still) from the run's totals. The lane env's reward is Duckietown's, ``speed *
dot_dir - 10 |dist|`` and -1000 off the road; a step earns it where it is positive and nothing
otherwise (TorchRL's ``RewardClipping`` at 0), so a robot standing still earns nothing
and a violation costs what it costs in Fleet-DAgger: the robot idles until a teacher has spent
``t_R`` steps resetting it (those steps are human actions), not a -1000 that would make ROHE's
sign depend on one crash.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import csv
import json
import multiprocessing
import statistics
import time
from pathlib import Path

import torch
from torchrl.envs import RewardClipping

from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.cli.flag_types import parse_params
from torchrl_upms.fleet import FleetTeacher, make_priority, priority_names, rohe, with_fleet_state
from torchrl_upms.record.reports import write_metrics_csv
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer

PENDULUM_COST = 16.2736044  # Pendulum-v1's largest cost per step: pi^2 + 0.1 * 8^2 + 0.001 * 2^2
ENVS = {  # N, the trainer's protocol, the env's own defaults
    "lane": {"robots": 100, "horizon": 128, "episodes": 5, "epochs": 10},
    "lane-camera": {"robots": 64, "horizon": 128, "episodes": 5, "epochs": 5},
    "pendulum": {"robots": 100, "horizon": 200, "episodes": 5, "epochs": 10},
}


def build(env_name: str, robots: int, seed: int, ray_workers: int = 0):
    """The env (N robots), the teacher of one slot, the learner and the violation flag. With
    ``ray_workers``, Pendulum's robots run in that many Ray actors
    (:class:`~torchrl_upms.envs.ray_batched.RayBatchedEnv`), the policy here."""
    from torchrl_upms import keys

    if env_name.startswith("lane"):
        from torchrl_upms.envs import PurePursuitTeacher, make_env
        from torchrl_upms.envs.lane.signals import STATE_DIM
        from torchrl_upms.modules.models import make_camera_learner, make_state_learner

        obs = "camera" if env_name == "lane-camera" else "state"
        env = make_env("lane", "udem1", num_envs=robots, obs=obs, seed=seed)
        env.append_transform(RewardClipping(clamp_min=0.0, clamp_max=float("inf")))  # docstring
        learner = make_camera_learner() if obs == "camera" else make_state_learner(STATE_DIM)
        return env, PurePursuitTeacher(env.base_env.map), learner, keys.OUT_OF_BOUNDS
    from torchrl_upms.envs.pendulum import make_pendulum_base, make_pendulum_teacher
    from torchrl_upms.envs.ray_batched import RayBatchedEnv
    from torchrl_upms.modules.models import make_state_learner
    from torchrl_upms.modules.teachers import with_teacher_state

    # The learner first: building a local gymnasium env draws from torch's generator.
    learner = make_state_learner(3, action_dim=1, hidden=(128, 128))
    if ray_workers:
        base = RayBatchedEnv(make_pendulum_base, robots, ray_workers)
    else:
        base = make_pendulum_base(robots)
    env = with_teacher_state(base)
    env.set_seed(seed)
    return env, make_pendulum_teacher(sticky=True), learner, None


def parse_priority(label: str) -> tuple[str, dict]:
    """``NAME`` or ``NAME:key=value,...``: a registry name and its parameters, each value an
    int, a float, ``true``/``false`` or else a string (``cur:order=UC``: Fleet-EnsembleDAgger;
    ``cur:order=C``: the benchmark's BC baseline), checked by building the priority once (an
    unknown parameter or a bad value fails here, naming the label, before any run). A random
    priority's ``action_budget`` is spread over the mixed steps unless ``num_steps`` is given.

    Examples:
        >>> parse_priority("cur:uncertainty_thresh=0.05,order=UC,free_teachers=false")
        ('cur', {'uncertainty_thresh': 0.05, 'order': 'UC', 'free_teachers': False})
        >>> parse_priority("cur:order=XY")
        Traceback (most recent call last):
        ...
        ValueError: 'cur:order=XY': order must be a permutation or subset of 'CUR', got 'XY'.
    """
    name, _, spec = label.partition(":")
    if name not in priority_names():
        raise ValueError(f"Unknown fleet priority {name!r}; known: {', '.join(priority_names())}.")
    try:
        params = parse_params(spec)
        filled = {"num_steps": 1} if "action_budget" in params else {}  # run_one's protocol
        make_priority(name, **{**filled, **params})
    except TypeError as error:  # an unknown keyword
        raise ValueError(f"{label!r}: {error}") from None
    except ValueError as error:
        raise ValueError(f"{label!r}: {error}") from None
    return name, params


def run_one(  # noqa: PLR0913
    args: dict,
    priority: str,
    m: int,
    seed: int,
    run_dir: Path,
    budget: float | None = None,
    label: str | None = None,
) -> dict:
    """One run; its rows under ``run_dir`` and its summary (also returned). ``budget``: a
    random priority's human-action budget over the mixed episodes (``label`` names the row)."""
    if args["threads"]:
        torch.set_num_threads(args["threads"])
    protocol = {**ENVS[args["env"]], **{k: args[k] for k in ENVS["lane"] if args.get(k)}}
    robots = protocol["robots"]
    torch.manual_seed(seed)
    if args["ray"] and args["env"] != "pendulum":
        raise ValueError("--ray splits Pendulum's robots (module docstring); not the lane env's.")
    if args["ray"]:
        from torchrl_upms.collectors.local_ray import start_local_ray

        start_local_ray(args["ray"])
    env, script, learner, violation = build(args["env"], robots, seed, args["ray"])
    name, params = parse_priority(priority)
    if budget is not None:  # the budget-matched random: the reference's budgeted freeing
        params = {**params, "action_budget": budget}
    if "action_budget" in params and "num_steps" not in params:  # over the mixed steps
        params["num_steps"] = (protocol["episodes"] - 1) * protocol["horizon"]
    fleet = FleetTeacher(
        script,
        num_robots=robots,
        num_teachers=m,
        priority=name,
        priority_params=params,
        min_time=args["min_time"],
        reset_time=args["reset_time"],
        violation_key=violation,
        action_spec=env.action_spec_unbatched,
        seed=seed,
        teleoperate=args["teleoperate"],
    )
    started = time.time()
    trainer = InteractiveTrainer(
        with_fleet_state(env, fleet),
        fleet,
        learner,
        make_algorithm(args["algorithm"]),
        episodes=protocol["episodes"],
        horizon=protocol["horizon"],
        epochs=protocol["epochs"],
        seed=seed,
        checkpoint_dir=run_dir / "checkpoint",
        log_dir=run_dir / "logs",
        progress=False,
    )
    try:
        rows = trainer.train(resume=True)
    finally:
        trainer.close()
        if args["ray"]:
            import ray

            ray.shutdown()
    write_metrics_csv(rows, run_dir / "metrics.csv")
    row = summarise(rows, args["env"], label or priority, m, seed, robots)
    row["budget"], row["teleoperate"] = budget, args["teleoperate"]
    row["wall_s"] = round(time.time() - started, 1)
    (run_dir / "summary.json").write_text(json.dumps(row))
    return row


def summarise(rows: list[dict], env: str, priority: str, m: int, seed: int, n: int) -> dict:
    """The run's totals (every episode, the teachers' episode 0 included, as the paper's
    ROHE counts the whole run) and the mixed episodes' alone."""

    def total(key, part=rows):
        values = [r.get(key) for r in part]
        return None if any(v in (None, "") for v in values) else sum(float(v) for v in values)

    mixed = rows[1:]
    reward, actions, frames = total("reward"), total("fleet_human_actions"), total("frames")
    acted_mixed = total("fleet_acted_steps", mixed)
    if env == "pendulum":  # a cost: ROHE on the reward mapped to [0, 1]
        reward = frames + reward / PENDULUM_COST
        mixed_reward = total("frames", mixed) + total("reward", mixed) / PENDULUM_COST
    else:
        mixed_reward = total("reward", mixed)
    return {
        "env": env,
        "priority": priority,
        "M": m,
        "N": n,
        "seed": seed,
        "rohe": rohe(reward, int(actions), m, n),
        "rohe_mixed": rohe(mixed_reward, int(total("fleet_human_actions", mixed)), m, n),
        "rohe_acted": None if acted_mixed is None else rohe(mixed_reward, int(acted_mixed), m, n),
        "demo_human_actions": rows[0].get("fleet_human_actions"),
        "acted_mixed": acted_mixed,
        "reward": total("reward"),
        "frames": frames,
        "human_actions": actions,
        "human_actions_mixed": total("fleet_human_actions", mixed),
        "interventions": total("interventions"),
        "learner_steps": total("learner_steps"),
        "violations": total("safety_violations"),
        "violations_mixed": total("safety_violations", mixed),
        "hard_resets": total("fleet_hard_resets"),
        "idle": total("fleet_idle_robot_steps"),
        "utilisation_mixed": statistics.mean(float(r["fleet_utilisation"]) for r in mixed),
        "rows": total("rows_added"),
    }


# ------------------------------------------------------------------- reports
COLUMNS = (
    "rohe_acted",
    "rohe",
    "rohe_mixed",
    "reward_per_step",
    "acted_mixed",
    "human_actions_mixed",
    "violations_mixed",
    "hard_resets",
    "idle",
    "utilisation_mixed",
)


def mean_rows(rows: list[dict]) -> list[dict]:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["priority"], int(r["M"])), []).append(r)
    out = []
    for (priority, m), part in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        row = {"priority": priority, "M": m, "seeds": len(part)}
        row["rohe_median"] = statistics.median(float(r["rohe"]) for r in part)
        acted = [float(r["rohe_acted"]) for r in part if r.get("rohe_acted") is not None]
        row["rohe_acted_median"] = statistics.median(acted) if acted else None
        for c in COLUMNS:  # None where the env has no such count (Pendulum's violations)
            values = [float(r[c]) for r in part if r.get(c) is not None]
            row[c] = statistics.mean(values) if values else None
            row[c + "_std"] = statistics.stdev(values) if len(values) > 1 else 0.0
        out.append(row)
    return out


def report(out: Path) -> None:
    rows = [json.loads(p.read_text()) for p in sorted(out.glob("runs/*/summary.json"))]
    if not rows:
        print(f"no finished run under {out}")
        return
    for r in rows:  # the env's own reward (the lane's clipped at 0) per robot-step
        r["reward_per_step"] = r["reward"] / r["frames"]
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "summary.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    means = mean_rows(rows)
    lines = [
        "| priority | M | seeds | ROHE (mixed, acted) | median | ROHE (run, attended) | median | "
        "ROHE (mixed, attended) | reward / step | acted steps (mixed) | attended steps (mixed) | "
        "violations | hard resets | idle robot-steps | utilisation |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in means:
        cells = ["-" if r[c] is None else f"{r[c]:.4g} ± {r[c + '_std']:.2g}" for c in COLUMNS]
        cells.insert(2, f"{r['rohe_median']:.4g}")
        median = r["rohe_acted_median"]
        cells.insert(1, "-" if median is None else f"{median:.4g}")
        lines.append(f"| {r['priority']} | {r['M']} | {r['seeds']} | " + " | ".join(cells) + " |")
    for m in sorted({r["M"] for r in means}):
        at_m = {r["priority"]: r for r in means if r["M"] == m}
        for base, ref in sorted(at_m.items()):
            if not base.startswith("random") or not ref["rohe_acted_median"]:
                continue
            ratios = ", ".join(
                f"{p} {r['rohe_acted'] / ref['rohe_acted']:.2f}x "
                f"({r['rohe_acted_median'] / ref['rohe_acted_median']:.2f}x)"
                for p, r in sorted(at_m.items())
                if p != base and r["rohe_acted"] is not None
            )
            lines.append(f"\nM = {m}: ROHE (mixed, acted) over {base}'s, means (medians): {ratios}")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(rows, means, out)


def plot(rows: list[dict], means: list[dict], out: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no plots")
        return
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
    for priority in sorted({r["priority"] for r in means}):
        spent = [r for r in rows if r["priority"] == priority and r.get("rohe_acted") is not None]
        axes[2].scatter(
            [r["acted_mixed"] for r in spent],
            [r["rohe_acted"] for r in spent],
            label=priority,
            s=18,
        )
        part = [r for r in means if r["priority"] == priority]
        ms = [r["M"] for r in part]
        axes[0].errorbar(
            ms,
            [r["rohe"] for r in part],
            yerr=[r["rohe_std"] for r in part],
            marker="o",
            capsize=3,
            label=priority,
        )
        runs = [r for r in rows if r["priority"] == priority]
        runs = [r for r in runs if r["violations_mixed"] is not None]
        axes[1].scatter(
            [r["human_actions_mixed"] for r in runs],
            [r["violations_mixed"] for r in runs],
            label=priority,
            s=18,
        )
    axes[0].set_xlabel("M (teachers)")
    axes[0].set_ylabel("ROHE (the run)")
    axes[0].set_xscale("log")
    axes[2].set_xlabel("steps a human acted (mixed episodes)")
    axes[2].set_ylabel("ROHE (mixed episodes, acted steps)")
    axes[2].set_yscale("symlog", linthresh=0.1)  # ROHE = (M/N) R where no human acted
    axes[1].set_xlabel("human actions (mixed episodes)")
    axes[1].set_ylabel("safety violations (mixed episodes)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    env = rows[0]["env"]
    axes[0].set_title(f"{env}: return on human effort, N = {rows[0]['N']}")
    axes[1].set_title(f"{env}: violations against human actions")
    axes[2].set_title(f"{env}: ROHE against human effort, per run")
    fig.tight_layout()
    fig.savefig(out / "fleet.png", dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="lane", choices=sorted(ENVS))
    parser.add_argument(
        "--priorities",
        default=" ".join(priority_names()),
        help="space-separated NAME or NAME:key=value,... (e.g. 'random cur:uncertainty_thresh=0')",
    )
    parser.add_argument("--teachers", default="1,5,10,25", help="M, comma-separated")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--algorithm", default="upms-risk")
    parser.add_argument("--robots", type=int, default=None, help="N (default: the env's)")
    parser.add_argument("--episodes", type=int, default=None)
    parser.add_argument("--horizon", type=int, default=None)
    parser.add_argument("--epochs", type=int, default=None)
    parser.add_argument("--min-time", type=int, default=5, help="t_T")
    parser.add_argument("--reset-time", type=int, default=5, help="t_R")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--ray", type=int, default=0, help="Pendulum's robots in W Ray actors")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (processes)")
    parser.add_argument("--out", default=None, help="default: runs/fleet_ENV")
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument(
        "--teleoperate",
        action="store_true",
        help="an attended robot's teacher always acts (Fleet-DAgger's semantics)",
    )
    parser.add_argument(
        "--match-budget",
        default=None,
        metavar="LABEL",
        help="also run random with, per M and seed, the budget LABEL's run spent (its steps a "
        "human acted in the mixed episodes); LABEL's runs first",
    )
    args = parser.parse_args()
    check_args(parser, args)
    keep_freed_memory()
    out = Path(args.out or f"runs/fleet_{args.env.replace('-', '_')}")
    todo = []
    for priority in args.priorities.split(" "):
        for m in teachers(args):
            for seed in range(args.seeds):
                run_dir = out / "runs" / f"{tag(priority)}-M{m}-seed{seed}"
                if not args.report_only and not (run_dir / "summary.json").exists():
                    todo.append((vars(args), priority, m, seed, run_dir))
    announce = "{priority} M={M} seed {seed}: ROHE {rohe:.4g}, {human_actions:.0f} human actions, "
    announce += "{violations} violations, {wall_s:.0f} s"
    if args.jobs > 1 and len(todo) > 1:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
            for row in pool.map(run_one, *zip(*todo, strict=True)):
                print(announce.format(**row), flush=True)
    else:
        for job in todo:
            print(announce.format(**run_one(*job)), flush=True)
    if args.match_budget and not args.report_only:
        for job in matched_random(args, out):
            print(announce.format(**run_one(*job)), flush=True)
    report(out)


def tag(priority: str) -> str:
    """A priority label as a folder name."""
    return priority.replace(":", "-").replace("=", "").replace(",", "-")


def teachers(args: argparse.Namespace) -> list[int]:
    """The Ms of ``--teachers``."""
    return [int(x) for x in args.teachers.split(",")]


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` (exit 2, before any run or file) for flags that cannot work."""
    for priority in args.priorities.split(" "):
        try:
            parse_priority(priority)
        except ValueError as error:
            parser.error(f"--priorities: {error}")
    try:
        ms = teachers(args)
    except ValueError:
        parser.error(f"--teachers takes comma-separated ints, got {args.teachers!r}")
    if not ms or min(ms) < 1:
        parser.error(f"--teachers takes ints >= 1, got {args.teachers!r}")
    for name in ("seeds", "robots", "episodes", "horizon", "epochs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name} must be >= 1, got {value}")
    if args.match_budget is not None:
        try:
            parse_priority(args.match_budget)
        except ValueError as error:
            parser.error(f"--match-budget: {error}")
        episodes = args.episodes or ENVS[args.env]["episodes"]
        if episodes < 2:
            parser.error("--match-budget needs mixed episodes: --episodes >= 2")


def matched_random(args: argparse.Namespace, out: Path) -> list[tuple]:
    """The budget-matched random runs: per M and seed, random with the human-action budget
    ``--match-budget``'s run spent in its mixed episodes (as the paper's random runs are given
    the budget the other methods spent, ``scripts/random.sh`` of ifl_benchmark)."""
    jobs = []
    for m in teachers(args):
        for seed in range(args.seeds):
            source = out / "runs" / f"{tag(args.match_budget)}-M{m}-seed{seed}" / "summary.json"
            if not source.exists():
                raise SystemExit(f"--match-budget: {source} is missing (run its priority first)")
            spent = json.loads(source.read_text())
            budget = spent.get("acted_mixed") or spent["human_actions_mixed"]
            run_dir = out / "runs" / f"random-budget-{tag(args.match_budget)}-M{m}-seed{seed}"
            if not (run_dir / "summary.json").exists():
                label = f"random (budget of {args.match_budget})"
                jobs.append((vars(args), "random", m, seed, run_dir, float(budget), label))
    return jobs


if __name__ == "__main__":
    main()
