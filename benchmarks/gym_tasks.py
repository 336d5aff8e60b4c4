"""The gymnasium tasks' table: rules x seeds on LunarLander (discrete and continuous) and
CartPole, each rule's learner alone against the teacher alone on the same held-out seeds.

Every (rule, seed) is one run of the task's recipe (``torchrl-upms train lunar-lander``,
``... --continuous``, ``train cart-pole``: the recipe's protocol, 10 episodes x 1000 steps for
the lander, 10 x 500 for the pole, one env, episode 0 the teacher alone) in this process, into
``OUT/<task>/seed<S>/``. Per rule, over the seeds: the expert queries (``interventions``, every
episode), the training crashes (``safety_violations``: the lander's crash, the pole's fall),
and the learner alone on 10 held-out seeds (its episodes' mean return and success rate,
``eval_episode_return`` / ``eval_success_rate`` of the run's last row), beside the teacher
alone on the same seeds. Writes ``OUT/<task>/table.md``.

Rule variants are registered here by name (``upms-cal-q0.95``: upms-cal at quantile 0.95), as
a user registers a rule of their own.

    python benchmarks/gym_tasks.py --task lunar-lander --seeds 0 1 2
    python benchmarks/gym_tasks.py --task cart-pole --rules supervised,upms-ne --seeds 0
"""

from __future__ import annotations

import argparse
import csv
import importlib
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from torchrl_upms.trainers.algorithms import REGISTRY, make_algorithm, register

TASKS = {  # name: (recipe module, recipe flags)
    "lunar-lander": ("torchrl_upms.cli.recipes.lunar_lander", []),
    "lunar-lander-continuous": ("torchrl_upms.cli.recipes.lunar_lander", ["--continuous"]),
    "cart-pole": ("torchrl_upms.cli.recipes.cart_pole", []),
}
VARIANTS = {  # name: (registered rule, its parameters)
    "upms-cal-q0.95": ("upms-cal", {"quantile": 0.95}),
    "upms-cal-q0.97": ("upms-cal", {"quantile": 0.97}),
    "upms-cal-q0.99": ("upms-cal", {"quantile": 0.99}),
    "upms-cal-graded-q0.95": ("upms-cal-graded", {"quantile": 0.95}),
    "upms-cal-q0.96": ("upms-cal", {"quantile": 0.96}),
    # the conformal rule's tolerance in the lander's action units ([-1, 1]; the default 1.6 is
    # the lane's)
    "upms-conformal-tau0.25": ("upms-conformal", {"tau": 0.25}),
    "upms-conformal-tau0.5": ("upms-conformal", {"tau": 0.5}),
}
DEFAULT_RULES = (
    "supervised,dagger,hg-dagger,dropout-dagger,ensemble-dagger,safe-dagger,upms,upms-ne,"
    "upms-ne-sl,upms-sticky,upms-cal,upms-cal-graded,upms-cal-q0.95,upms-conformal"
)


def register_variants() -> None:
    """Every :data:`VARIANTS` rule under its own name (once)."""
    for name, (base, params) in VARIANTS.items():
        if name not in REGISTRY:
            register(replace(make_algorithm(base, **params), name=name))


def teacher_alone(task: str) -> dict:
    """The teacher on the recipe's held-out evaluation (its seeds and horizon)."""
    module, flags = TASKS[task]
    recipe = importlib.import_module(module).RECIPE
    training_recipe = importlib.import_module("torchrl_upms.cli.training_recipe")
    args = training_recipe.make_parser(recipe, None, None).parse_args(flags)
    return recipe.teacher_alone(args)


def run_seed(task: str, rules: str, seed: int, out: Path) -> Path:
    """One seed of every rule, through the recipe; its ``metrics.csv``."""
    module, flags = TASKS[task]
    folder = out / f"seed{seed}"
    if (folder / "metrics.csv").exists():
        return folder / "metrics.csv"
    argv = [*flags, "--algorithm", rules, "--seed", str(seed), "--threads", "1"]
    # --replace: a seed stopped before its metrics.csv is trained anew (as before the run
    # folders were guarded).
    importlib.import_module(module).main([*argv, "--out", str(folder), "--replace"])
    return folder / "metrics.csv"


def _number(value: str) -> float | None:
    return None if value in ("", "None") else float(value)


def totals(paths: list[Path]) -> dict[str, list[dict]]:
    """Per rule, one dict a seed: queries, crashes, the learner's return and success."""
    out: dict[str, list[dict]] = {}
    for path in paths:
        rows = list(csv.DictReader(path.open()))
        for rule in dict.fromkeys(r["algorithm"] for r in rows):
            run = [r for r in rows if r["algorithm"] == rule]
            out.setdefault(rule, []).append(
                {
                    "queries": sum(int(r["interventions"]) for r in run),
                    "crashes": sum(int(r["safety_violations"] or 0) for r in run),
                    "return": _number(run[-1]["eval_episode_return"]),
                    "success": _number(run[-1]["eval_success_rate"]),
                }
            )
    return out


def _stat(values: list[float | None], fmt: str) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "n/a"
    return f"{fmt.format(np.mean(known))} +- {fmt.format(np.std(known))}"


def table(task: str, per_rule: dict[str, list[dict]], teacher: dict) -> str:
    """The markdown table and the goals' lines."""
    base = per_rule.get("supervised")
    supervised = np.mean([r["queries"] for r in base]) if base else None
    t_return, t_success = teacher["eval_episode_return"], teacher["eval_success_rate"]
    lines = [
        f"| rule ({task}) | seeds | expert queries | share of supervised's | training crashes "
        "| learner return | / teacher's | learner success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for rule, runs in per_rule.items():
        queries = [r["queries"] for r in runs]
        share = "n/a" if supervised is None else f"{np.mean(queries) / supervised:.3f}"
        returns = [r["return"] for r in runs]
        known = [v for v in returns if v is not None]
        ratio = f"{np.mean(known) / t_return:.3f}" if known and t_return else "n/a"
        lines.append(
            f"| {rule} | {len(runs)} | {_stat(queries, '{:.0f}')} | {share} | "
            f"{_stat([r['crashes'] for r in runs], '{:.1f}')} | {_stat(returns, '{:.1f}')} | "
            f"{ratio} | {_stat([r['success'] for r in runs], '{:.3f}')} |"
        )
    lines.append(f"| teacher alone | | | | | {t_return:.1f} | 1.000 | {t_success:.3f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=TASKS, required=True)
    parser.add_argument("--rules", default=DEFAULT_RULES, help="comma-separated rule names")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", default="runs/gym_tasks")
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_variants()
    out = Path(args.out) / args.task
    started = time.time()
    paths = [run_seed(args.task, args.rules, seed, out) for seed in args.seeds]
    teacher = teacher_alone(args.task)
    text = table(args.task, totals(paths), teacher)
    wall = time.time() - started
    footer = f"\nseeds {args.seeds}; {wall:.0f} s of wall time (runs stored before not rerun)\n"
    (out / "table.md").write_text(text + "\n" + footer)
    print(text + footer)


if __name__ == "__main__":
    main()
