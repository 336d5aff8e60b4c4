"""Throughput: MC dropout batched vs a loop, the mixing policy's overhead, env steps/s.

Every comparison is measured side by side in one run and printed as markdown tables.

    python benchmarks/throughput.py            # everything (about 3 minutes on 2 cores)
    python benchmarks/throughput.py --quick    # fewer repetitions
"""

from __future__ import annotations

import argparse
import platform
import time

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv

from torchrl_upms import RationalMixPolicy, keys, teacher_state_primer
from torchrl_upms.allocator import keep_freed_memory
from torchrl_upms.envs.lane_following import STATE_DIM, LaneFollowingEnv
from torchrl_upms.envs.lane_teacher import PurePursuitTeacher
from torchrl_upms.models import make_camera_learner, make_state_learner

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--quick", action="store_true")
parser.add_argument("--threads", type=int, default=None)
args = parser.parse_args()
keep_freed_memory()  # reuse freed activations (no page faults per step)
if args.threads:
    torch.set_num_threads(args.threads)
REPS = 3 if args.quick else 7


def best_of(fn, reps: int = REPS, inner: int = 1) -> float:
    """Best wall time of ``inner`` calls, over ``reps`` repetitions (seconds per call)."""
    fn()
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - start) / inner)
    return min(times)


print(
    f"# throughput, {platform.processor() or platform.machine()}, "
    f"{torch.get_num_threads()} torch threads, torch {torch.__version__}\n"
)

# ------------------------------------------------------------- MC dropout: batch vs loop
print("## MC dropout, 25 samples: one batched forward vs a Python loop of 25 passes\n")
print("| learner | batch | loop (ms) | batched (ms) | speed-up |")
print("|---|---|---|---|---|")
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
        "CNN, dropout everywhere (full net x 25)",
        make_camera_learner(mc="full"),
        "pixels",
        lambda n: torch.randint(0, 255, (n, 60, 80, 3), dtype=torch.uint8),
    ),
]
with torch.no_grad():
    for name, learner, key, make in cases:
        for n in (1, 64):
            x = make(n)
            td = TensorDict({key: x}, [n])

            def loop(learner=learner, x=x):
                samples = torch.stack([learner.predict(x) for _ in range(25)])
                return samples.mean(0), samples.var(0, correction=0)

            def batched(learner=learner, td=td):
                return learner(td.clone())

            t_loop = best_of(loop, inner=3)
            t_batch = best_of(batched, inner=3)
            print(
                f"| {name} | {n} | {t_loop * 1e3:.2f} | {t_batch * 1e3:.2f} | "
                f"{t_loop / t_batch:.1f}x |"
            )


# ----------------------------------------------------- collector: mix policy vs learner
class LearnerActs(TensorDictModuleBase):
    """The learner alone: executes its mean action."""

    in_keys = [keys.LEARNER_ACTION]
    out_keys = [keys.ACTION]

    def forward(self, td):
        td.set(keys.ACTION, td.get(keys.LEARNER_ACTION))
        return td


def collector_fps(policy, obs: str, num_envs: int, steps: int) -> float:
    env = TransformedEnv(
        LaneFollowingEnv("udem1", num_envs=num_envs, obs=obs, seed=0), teacher_state_primer()
    )
    collector = Collector(
        env,
        policy,
        frames_per_batch=num_envs * steps,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    try:
        it = iter(collector)
        next(it)  # warm-up
        best = 0.0
        for _ in range(max(2, REPS // 2)):
            start = time.perf_counter()
            next(it)
            best = max(best, num_envs * steps / (time.perf_counter() - start))
        return best
    finally:
        collector.shutdown()


print("\n## Collector step at 64 envs: RationalMixPolicy vs the same learner alone\n")
print("| obs | learner alone (frames/s) | RationalMixPolicy (frames/s) | overhead |")
print("|---|---|---|---|")
for obs, learner in [("state", make_state_learner(STATE_DIM)), ("camera", make_camera_learner())]:
    alone = TensorDictSequential(learner, LearnerActs())
    mixed = RationalMixPolicy(PurePursuitTeacher(), learner)
    steps = 64 if obs == "state" else 16
    fps_alone = collector_fps(alone, obs, 64, steps)
    fps_mixed = collector_fps(mixed, obs, 64, steps)
    print(
        f"| {obs} | {fps_alone:,.0f} | {fps_mixed:,.0f} | "
        f"{(fps_alone / fps_mixed - 1) * 100:+.1f}% |"
    )

# ------------------------------------------------------------------------- env steps/s
print("\n## LaneFollowingEnv steps/s, teacher in the loop (env.step_and_maybe_reset)\n")
print("| envs | camera 60x80 (steps/s) | state (steps/s) |")
print("|---|---|---|")
for n in (1, 16, 64, 256):
    rates = []
    for obs in ("camera", "state"):
        env = LaneFollowingEnv("udem1", num_envs=n, obs=obs, seed=0)
        teacher = PurePursuitTeacher(env.map, always=True, sticky=False)
        state = {"td": env.reset()}
        steps = 50

        def run(env=env, teacher=teacher, state=state, steps=steps):
            td = state["td"]
            for _ in range(steps):
                td = teacher(td)
                td.set(keys.ACTION, td.get(keys.TEACHER_ACTION))
                _, td = env.step_and_maybe_reset(td)
            state["td"] = td

        rates.append(n * steps / best_of(run))
    print(f"| {n} | {rates[0]:,.0f} | {rates[1]:,.0f} |")
