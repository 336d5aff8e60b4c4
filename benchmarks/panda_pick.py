"""gym-hil's PandaPickCube: the rules of a short table with the scripted pick teacher.

Each rule trains a state learner for ``--episodes`` protocol episodes of ``--horizon`` steps
with :class:`~torchrl_upms.envs.gym_hil_teacher.PickTeacher` (episode 0 is the teacher's
alone, as the protocol has it; Adam at 1e-3, 10 epochs after each episode); the table has,
per rule, the interventions and the violations (out-of-bounds steps: a command out of the
tool's workspace, or the cube out of its area) over the run, and the final learner's success
alone on ``--eval-episodes`` new cubes (each up to 100 steps) with its violations there. The
teacher's own success on the same cubes comes first. Needs the gym-hil extra and, headless,
``MUJOCO_GL=egl``:

    MUJOCO_GL=egl python benchmarks/panda_pick.py --seeds 1 --out /tmp/panda_pick

Writes ``metrics.csv`` (the trainer's rows) and ``table.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import functools
import time
from pathlib import Path

import torch

from torchrl_upms import keys
from torchrl_upms.envs.gym_hil import make_panda_pick_env, pick_episodes
from torchrl_upms.envs.gym_hil_teacher import PickTeacher, make_panda_learner, pick_action
from torchrl_upms.trainers.trainer import InteractiveTrainer

RULES = ("dagger", "hg-dagger", "upms-ne", "upms-conformal")
EVAL_SEED = 1000  # the evaluation cubes: seeds apart from the training ones

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--algorithms", default=",".join(RULES))
parser.add_argument("--seeds", type=int, default=1)
parser.add_argument("--episodes", type=int, default=10)
parser.add_argument("--horizon", type=int, default=100)
parser.add_argument("--eval-episodes", type=int, default=10)
parser.add_argument("--out", type=Path, default=Path("panda_pick_out"))
args = parser.parse_args()
torch.set_num_threads(1)


def learner_actor(learner):
    def act(td):
        return learner(td)[keys.LEARNER_ACTION]

    return act


def run(algorithm: str, seed: int) -> tuple[list[dict], dict]:
    torch.manual_seed(seed)
    learner = make_panda_learner()
    trainer = InteractiveTrainer(
        functools.partial(make_panda_pick_env),
        PickTeacher(),
        learner,
        algorithm,
        # The paper's AdaGrad at 1e-3 is for the lane CNN; this MLP fits the pick with Adam.
        optimizer=torch.optim.Adam(learner.parameters(), lr=1e-3),
        episodes=args.episodes,
        horizon=args.horizon,
        seed=seed,
        log_dir=args.out / "logs",
        progress=False,
    )
    try:
        rows = trainer.train()
        learner = trainer.learner.eval()
    finally:
        trainer.close()
    env = make_panda_pick_env()
    try:
        with torch.no_grad():
            alone = pick_episodes(
                learner_actor(learner), env, episodes=args.eval_episodes, seed=EVAL_SEED + seed
            )
    finally:
        env.close()
    return rows, alone


def main() -> None:
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.time()
    env = make_panda_pick_env()
    seeds = range(args.seeds)
    teacher = [
        pick_episodes(pick_action, env, episodes=args.eval_episodes, seed=EVAL_SEED + s)
        for s in seeds
    ]
    env.close()
    lines = [
        "| rule | interventions per run (seeds) | violations per run | learner alone: "
        "success | learner alone: violations per episode |",
        "|---|---|---|---|---|",
        f"| teacher alone | | | {sum(t['success_rate'] for t in teacher) / len(teacher):.2f} | "
        f"{sum(t['violations'] for t in teacher) / len(teacher):.2f} |",
    ]
    all_rows = []
    for algorithm in args.algorithms.split(","):
        runs = [run(algorithm, seed) for seed in seeds]
        interventions = [sum(r["interventions"] for r in rows) for rows, _ in runs]
        violations = [sum(r["safety_violations"] for r in rows) for rows, _ in runs]
        success = [alone["success_rate"] for _, alone in runs]
        alone_violations = [alone["violations"] for _, alone in runs]
        lines.append(
            f"| {algorithm} | {sum(interventions) / len(runs):.0f} "
            f"({', '.join(map(str, interventions))}) | "
            f"{', '.join(map(str, violations))} | "
            f"{sum(success) / len(runs):.2f} ({', '.join(f'{s:.1f}' for s in success)}) | "
            f"{sum(alone_violations) / len(runs):.2f} |"
        )
        print(lines[-1], f"[{time.time() - started:.0f} s]", flush=True)
        for rows, _ in runs:
            all_rows += rows
    with open(args.out / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=sorted({k for r in all_rows for k in r}))
        writer.writeheader()
        writer.writerows(all_rows)
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"{time.time() - started:.0f} s")


if __name__ == "__main__":
    main()
