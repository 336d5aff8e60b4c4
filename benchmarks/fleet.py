"""Fleet teaching speed (issue 24): a LaneFollowingEnv fleet with its allocation, env steps/s.

N robots (state observation), M teachers (the pure-pursuit script), UPMS's rule on the fleet
with the default state learner (MC dropout, ``--samples`` passes)
(:class:`~torchrl_upms.fleet.FleetPolicy`), ``t_T`` and ``t_R``; per priority and per M:

* the fleet's env steps/s, everything in (learner, teacher, allocation, env);
* the allocation's share of a fleet step: the allocation alone (priority and
  ``fleet_step`` on the step's tensordict) against the whole fleet step, interleaved round
  by round, medians.

    python benchmarks/fleet.py --quick                       # N = 100, M = 10, C.U.R. (~20 s)
    python benchmarks/fleet.py --priorities cur,random,upms,thrifty --teachers 1,5,10,20,50
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch
from torchrl.envs.utils import step_mdp

from torchrl_upms import keys
from torchrl_upms._utils.allocator import keep_freed_memory
from torchrl_upms.envs import PurePursuitTeacher, make_env
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.fleet import FleetPolicy, FleetTeacher, fleet_step, with_fleet_state
from torchrl_upms.fleet.allocation import blocked_after
from torchrl_upms.fleet.priority_registry import PriorityContext
from torchrl_upms.mixing import RationalMixPolicy
from torchrl_upms.modules.models import make_state_learner

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--robots", type=int, default=100)
parser.add_argument("--teachers", default="10", help="M, comma-separated")
parser.add_argument("--priorities", default="cur", help="comma-separated registry names")
parser.add_argument("--min-time", type=int, default=5)
parser.add_argument("--reset-time", type=int, default=5)
parser.add_argument("--rounds", type=int, default=30)
parser.add_argument("--steps", type=int, default=20, help="env steps per round")
parser.add_argument("--samples", type=int, default=25, help="the learner's MC-dropout passes")
parser.add_argument("--threads", type=int, default=None)
parser.add_argument("--quick", action="store_true", help="fewer rounds")
args = parser.parse_args()
keep_freed_memory()
if args.threads:
    torch.set_num_threads(args.threads)
rounds = 10 if args.quick else args.rounds
PARAMS = {"cur": {"order": "CU"}, "thrifty": {"alpha_weight": 0.0}}  # no critic under UPMS


def build(priority: str, m: int):
    torch.manual_seed(0)
    env = make_env("lane", "udem1", num_envs=args.robots, obs="state", seed=0)
    fleet = FleetTeacher(
        PurePursuitTeacher(env.base_env.map),
        num_robots=args.robots,
        num_teachers=m,
        priority=priority,
        priority_params=PARAMS.get(priority),
        min_time=args.min_time,
        reset_time=args.reset_time,
        action_spec=env.action_spec_unbatched,
    )
    env = with_fleet_state(env, fleet)
    learner = make_state_learner(STATE_DIM, num_samples=args.samples)
    policy = FleetPolicy(RationalMixPolicy(fleet, learner))
    policy.set_episode(1)  # past the teacher-only episode
    return env, fleet, policy


def allocation_only(fleet: FleetTeacher, td) -> None:
    """What the fleet adds to a step: the priority and the allocation on the step's rows."""
    n = fleet.num_robots
    reset_left = blocked_after(
        td.get(keys.FLEET_RESET_LEFT).reshape(-1), td.get(keys.OUT_OF_BOUNDS).reshape(-1), 5
    )
    context = PriorityContext(
        td.get(keys.TEACHER_UNCERTAINTY).reshape(n),
        td.get(keys.LEARNER_UNCERTAINTY).reshape(n),
        reset_left > 0,
        fleet.num_teachers,
        fleet.policy,
        fleet.generator,
        fleet.max_variance,
    )
    priority = fleet.priority(td, context)
    fleet_step(
        priority,
        td.get(keys.FLEET_TEACHER).reshape(-1),
        td.get(keys.FLEET_ATTENDED).reshape(-1),
        reset_left,
        num_teachers=fleet.num_teachers,
        min_time=fleet.min_time,
    )


@torch.no_grad()
def measure(priority: str, m: int) -> dict:
    env, fleet, policy = build(priority, m)
    td = env.reset()
    for _ in range(5):  # warm-up
        td = step_mdp(env.step(policy(td)))
    step_s, alloc_s = [], []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(args.steps):
            td = step_mdp(env.step(policy(td)))
        step_s.append((time.perf_counter() - start) / args.steps)
        out = policy(td.clone())  # the step's tensordict, as the allocation read it
        start = time.perf_counter()
        for _ in range(args.steps):
            allocation_only(fleet, out)
        alloc_s.append((time.perf_counter() - start) / args.steps)
    step, alloc = statistics.median(step_s), statistics.median(alloc_s)
    return {
        "priority": priority,
        "M": m,
        "steps/s": args.robots / step,
        "step ms": 1e3 * step,
        "allocation ms": 1e3 * alloc,
        "share": alloc / step,
    }


print(
    f"# Fleet: N = {args.robots}, t_T = {args.min_time}, t_R = {args.reset_time}, "
    f"MC-dropout learner with {args.samples} passes; "
    f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads, "
    f"{rounds} rounds x {args.steps} steps (medians)\n"
)
print("| priority | M | env steps/s | fleet step, ms | allocation, ms | allocation share |")
print("|---|---|---|---|---|---|")
results = []
for name in args.priorities.split(","):
    for m in (int(x) for x in args.teachers.split(",")):
        r = measure(name, m)
        results.append(r)
        print(
            f"| {name} | {m} | {r['steps/s']:,.0f} | {r['step ms']:.2f} | "
            f"{r['allocation ms']:.3f} | {100 * r['share']:.1f} % |",
            flush=True,
        )
print("\n| goal | measured | met |\n|---|---|---|")
worst_rate = min(r["steps/s"] for r in results)
worst_share = max(r["share"] for r in results)
print(f"| >= 3,000 env steps/s (N = {args.robots}) | {worst_rate:,.0f} | {worst_rate >= 3000} |")
print(f"| allocation <= 5 % of a fleet step | {100 * worst_share:.1f} % | {worst_share <= 0.05} |")
