"""Throughput: MC dropout batched vs a loop, the mixing policy's overhead, env steps/s.

Every comparison is measured side by side in one run and printed as markdown tables.

    python benchmarks/throughput.py               # everything (about 75 s on 2 cores)
    python benchmarks/throughput.py --quick       # fewer rounds
    python benchmarks/throughput.py --device cuda # envs and learners on a GPU

Each comparison interleaves its candidates round by round and reports medians, so a slow
spell of a shared machine hits every candidate alike. The last table lists each speed goal
with its measured value, met or not met.
"""

from __future__ import annotations

import argparse
import copy
import platform
import statistics
import time

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv

from torchrl_upms import RationalMixPolicy, keys, teacher_state_primer
from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.envs.lane.env import STATE_DIM, LaneFollowingEnv
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
from torchrl_upms.modules.models import make_camera_learner, make_state_learner

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true")
parser.add_argument("--threads", type=int, default=None)
parser.add_argument("--device", default="cpu", help="where the envs and learners run")
args = parser.parse_args()
keep_freed_memory()  # reuse freed activations (no page faults per step)
if args.threads:
    torch.set_num_threads(args.threads)
ROUNDS = 5 if args.quick else 11
DEVICE = torch.device(args.device)
GOALS: list[tuple[str, str, bool]] = []  # (goal, measured, met)


def sync() -> None:
    if DEVICE.type == "cuda":
        torch.cuda.synchronize()


def paired(fns: dict, rounds: int = ROUNDS, inner: int = 3) -> dict[str, float]:
    """Median seconds per call of each function, the functions interleaved round by round (so
    a slow spell of the machine hits them all alike)."""
    for fn in fns.values():
        fn()
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            sync()
            start = time.perf_counter()
            for _ in range(inner):
                fn()
            sync()
            times[name].append((time.perf_counter() - start) / inner)
    return {name: statistics.median(t) for name, t in times.items()}


def goal(text: str, measured: str, met: bool) -> None:
    GOALS.append((text, measured, met))


print(
    f"# throughput, {platform.processor() or platform.machine()}, {torch.get_num_threads()} "
    f"torch threads, torch {torch.__version__}, device {DEVICE}\n"
)

# ------------------------------------------------------------- MC dropout: batch vs loop
print("## MC dropout, 25 samples: one batched forward vs a loop of 25 passes\n")
print(
    "| learner | batch | one deterministic pass (ms) | loop (ms) | batched (ms) "
    "| batched / one pass | loop / batched |"
)
print("|---|---|---|---|---|---|---|")
torch.manual_seed(0)
cases = [
    (
        "MLP (state, 7 -> 64 -> 64 -> 2)",
        make_state_learner(STATE_DIM),
        "observation",
        lambda n: torch.randn(n, STATE_DIM),
    ),
    (
        "CNN, dropout in the head (trunk once)",
        make_camera_learner(mc="head"),
        "pixels",
        lambda n: torch.randint(0, 255, (n, 60, 80, 3), dtype=torch.uint8),
    ),
    (
        "CNN, dropout in the residual block too (stem once)",
        make_camera_learner(mc="full"),
        "pixels",
        lambda n: torch.randint(0, 255, (n, 60, 80, 3), dtype=torch.uint8),
    ),
]
with torch.no_grad():
    for name, learner, key, make in cases:
        learner.to(DEVICE)
        deterministic = copy.deepcopy(learner).eval()  # dropout off: one pass, same keys
        for n in (1, 64):
            x = make(n).to(DEVICE)
            td = TensorDict({key: x}, [n], device=DEVICE)
            t = paired(
                {
                    "one": lambda td=td, d=deterministic: d(td.clone()),
                    "loop": lambda x=x, m=learner: torch.stack([m.predict(x) for _ in range(25)]),
                    "batched": lambda td=td, m=learner: m(td.clone()),
                }
            )
            print(
                f"| {name} | {n} | {t['one'] * 1e3:.2f} | {t['loop'] * 1e3:.2f} | "
                f"{t['batched'] * 1e3:.2f} | {t['batched'] / t['one']:.2f}x | "
                f"{t['loop'] / t['batched']:.1f}x |"
            )
            if n == 64 and "head" in name:
                ratio = t["batched"] / t["one"]
                goal(
                    "MC dropout in the head, 64 envs: <= 1.2x one pass",
                    f"{ratio:.2f}x",
                    ratio <= 1.2,
                )
            if n == 64 and "residual" in name:
                ratio = t["loop"] / t["batched"]
                goal(
                    "MC dropout through the net, 64 envs: no slower than the loop",
                    f"{ratio:.1f}x the loop's speed",
                    ratio >= 1.0,
                )


# ----------------------------------------------------- collector: mix policy vs learner
class LearnerActs(TensorDictModuleBase):
    """The learner alone: executes its mean action."""

    in_keys = [keys.LEARNER_ACTION]
    out_keys = [keys.ACTION]

    def forward(self, td):
        td.set(keys.ACTION, td.get(keys.LEARNER_ACTION))
        return td


def make_collector(policy, obs: str, num_envs: int, steps: int) -> Collector:
    env = TransformedEnv(
        LaneFollowingEnv("udem1", num_envs=num_envs, obs=obs, seed=0, device=DEVICE),
        teacher_state_primer(),
    )
    return Collector(
        env,
        policy,
        frames_per_batch=num_envs * steps,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )


print("\n## Collector step at 64 envs: RationalMixPolicy vs the same learner alone\n")
print(
    "The middle column also runs the teacher on every row (its gate and its action) but no "
    "rule: what is left between it and RationalMixPolicy is the mixing's own cost.\n"
)
print(
    "| obs | learner alone (frames/s) | learner + teacher, no rule | RationalMixPolicy | "
    "overhead | of which the teacher |"
)
print("|---|---|---|---|---|---|")
for obs, learner in [("state", make_state_learner(STATE_DIM)), ("camera", make_camera_learner())]:
    learner.to(DEVICE)
    steps = 64 if obs == "state" else 16
    teacher = PurePursuitTeacher(sticky=False)
    collectors = {
        "alone": make_collector(TensorDictSequential(learner, LearnerActs()), obs, 64, steps),
        "teacher": make_collector(
            TensorDictSequential(learner, teacher, LearnerActs()), obs, 64, steps
        ),
        "mixed": make_collector(RationalMixPolicy(PurePursuitTeacher(), learner), obs, 64, steps),
    }
    its = {name: iter(c) for name, c in collectors.items()}
    t = paired({name: (lambda it=it: next(it)) for name, it in its.items()}, inner=1)
    for c in collectors.values():
        c.shutdown()
    fps = {name: 64 * steps / sec for name, sec in t.items()}
    overhead = fps["alone"] / fps["mixed"] - 1
    teacher_share = fps["alone"] / fps["teacher"] - 1
    print(
        f"| {obs} | {fps['alone']:,.0f} | {fps['teacher']:,.0f} | {fps['mixed']:,.0f} | "
        f"{overhead * 100:+.1f}% | {teacher_share * 100:+.1f}% |"
    )
    goal(f"mixing overhead at 64 envs ({obs}): <= 5%", f"{overhead * 100:+.1f}%", overhead <= 0.05)

# ------------------------------------------------------------------------- env steps/s
print("\n## LaneFollowingEnv steps/s, teacher in the loop (env.step_and_maybe_reset)\n")
print("| envs | camera 60x80 | camera, compile_signals | state | state, compile_signals |")
print("|---|---|---|---|---|")
for n in (1, 16, 64, 256):
    rates = {}
    fns = {}
    for obs in ("camera", "state"):
        for compiled in (False, True):
            env = LaneFollowingEnv(
                "udem1", num_envs=n, obs=obs, seed=0, device=DEVICE, compile_signals=compiled
            )
            teacher = PurePursuitTeacher(env.map, always=True, sticky=False)
            state = {"td": env.reset()}
            steps = 25

            def run(env=env, teacher=teacher, state=state, steps=steps):
                td = state["td"]
                for _ in range(steps):
                    td = teacher(td)
                    td.set(keys.ACTION, td.get(keys.TEACHER_ACTION))
                    _, td = env.step_and_maybe_reset(td)
                state["td"] = td

            fns[(obs, compiled)] = run
    t = paired(fns, inner=1)
    rates = {k: n * 25 / sec for k, sec in t.items()}
    cells = " | ".join(f"{rates[(o, c)]:,.0f}" for o in ("camera", "state") for c in (False, True))
    print(f"| {n} | {cells} |")
    if n == 256:
        best = max(rates[("state", False)], rates[("state", True)])
        goal("state obs at 256 envs: >= 500,000 steps/s", f"{best:,.0f}", best >= 500_000)
    if n == 64:
        camera_64 = max(rates[("camera", False)], rates[("camera", True)])
print(
    f"\nCamera at 64 envs: {camera_64:,.0f} steps/s; against the real simulator's single-env rate "
    "it is measured side by side by benchmarks/simulator_rate.py (the duckietown venv)."
)

print("\n## Goals (issue 13), measured above\n")
print("| goal | measured | |")
print("|---|---|---|")
for text, measured, met in GOALS:
    print(f"| {text} | {measured} | {'met' if met else 'not met'} |")
