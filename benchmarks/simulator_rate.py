"""Steps/s of the real Duckietown simulator vs LaneFollowingEnv, side by side in one run.

Needs the simulator (the ``duckietown`` extra, numpy < 2) in the same venv:

    python benchmarks/simulator_rate.py --steps 600

The simulator runs headless (EGL) with a PD teacher on its lane pose; LaneFollowingEnv runs with
its pure-pursuit teacher, camera 60x80 (and the simulator at its 160x120 camera, the size the
paper downscaled from), at 1 and 64 envs, and at 64 with ``compile_signals=True``; the last
line is the speed goal (64 envs >= 100x the simulator).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from torchrl_upms import keys
from torchrl_upms.envs.duckietown_compat import apply_numpy_shim
from torchrl_upms.envs.lane.env import LaneFollowingEnv
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--steps", type=int, default=600)
parser.add_argument("--map", default="udem1")
args = parser.parse_args()
os.environ.pop("DISPLAY", None)  # headless: pyglet renders through EGL

apply_numpy_shim()
from gym_duckietown.envs import DuckietownEnv  # noqa: E402
from gym_duckietown.simulator import NotInLane  # noqa: E402

sim = DuckietownEnv(
    map_name=args.map,
    camera_width=160,
    camera_height=120,
    domain_rand=False,
    seed=0,
    max_steps=10**9,
)
sim.reset()


def pd_action() -> np.ndarray:
    try:
        lane = sim.get_lane_pos2(sim.cur_pos, sim.cur_angle)
    except NotInLane:
        return np.array([0.1, 0.0])
    return np.array([0.3, 2.0 * (10.0 * lane.dist + 3.0 * lane.angle_rad)])


failures = 0
sim.step(pd_action())
start = time.perf_counter()
for _ in range(args.steps):
    _, _, done, _ = sim.step(pd_action())
    if done:
        failures += 1
        sim.reset()
sim_rate = args.steps / (time.perf_counter() - start)

rates = {}
for n in (1, 64, "64c"):  # "64c": 64 envs with compile_signals=True
    env = LaneFollowingEnv(args.map, num_envs=int(str(n)[:2]), seed=0, compile_signals=n == "64c")
    teacher = PurePursuitTeacher(env.map, always=True, sticky=False)
    td = env.reset()
    steps = min(args.steps, 200)
    for _pass in range(2):  # the first pass warms up
        start = time.perf_counter()
        for _ in range(steps):
            td = teacher(td)
            td.set(keys.ACTION, td.get(keys.TEACHER_ACTION))
            _, td = env.step_and_maybe_reset(td)
        rates[n] = env.num_envs * steps / (time.perf_counter() - start)

print("| env | steps/s | vs the simulator |")
print("|---|---|---|")
print(
    f"| Duckietown simulator, 1 env, camera 160x120, PD teacher ({failures} resets) | "
    f"{sim_rate:,.0f} | 1.0x |"
)
for n, rate in rates.items():
    what = f"{n} env(s)" if n != "64c" else "64 envs, compile_signals=True"
    print(
        f"| LaneFollowingEnv, {what}, camera 60x80, pure pursuit | {rate:,.0f} | "
        f"{rate / sim_rate:.1f}x |"
    )
print(f"\ntorch {torch.__version__}, numpy {np.__version__}, {torch.get_num_threads()} threads")
ratio = max(rates[64], rates["64c"]) / sim_rate
met = "met" if ratio >= 100 else "not met"
print(f"goal: camera at 64 envs >= 100x the simulator's single-env rate: {ratio:.0f}x, {met}")
