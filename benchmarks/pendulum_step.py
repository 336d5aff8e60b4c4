"""One-env collection cost per step on Pendulum-v1: this library's collector vs imitation's.

Ours: ``InteractiveCollector`` over ``make_pendulum_env()`` (one gymnasium Pendulum-v1 through
TorchRL's ``GymEnv``) with the mixing policy of DAgger and of UPMS around the Pendulum
example's MLP learner (MC dropout, 25 samples); collection only (no training). Theirs, when the
``imitation`` package is importable in the same venv: DAgger's
``InteractiveTrajectoryCollector`` (beta = 0.5) around a Stable-Baselines3 MLP policy driven by
``rollout.generate_trajectories``, the expert another SB3 MLP policy (its quality does not
change the cost of a step). Both measured in this run, medians of interleaved rounds.

    python benchmarks/pendulum_step.py --imitation-python /path/to/venv-imitation/bin/python

imitation 1.0.1 pins gymnasium 0.29 (this project needs >= 1.0 for CarRacing-v3), so it lives
in a venv of its own: ``python -m venv V; V/bin/pip install torch==2.13.0 imitation``. Its
side runs there, in a worker that times one round per request, interleaved with ours.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import subprocess
import sys
import tempfile
import time

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--steps", type=int, default=1000, help="steps per timed round")
parser.add_argument("--rounds", type=int, default=5)
parser.add_argument("--threads", type=int, default=None)
parser.add_argument(
    "--imitation-python",
    default=None,
    help="a Python whose venv has imitation (it pins gymnasium 0.29, older than this "
    "project's); default: this Python, if it can import imitation",
)
parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
args = parser.parse_args()


def imitation_round_fn():
    """A function collecting ``args.steps`` steps with imitation's DAgger collector."""
    import gymnasium as gym
    import numpy as np
    from imitation.algorithms.dagger import InteractiveTrajectoryCollector
    from imitation.data import rollout
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make("Pendulum-v1")])
    rng = np.random.default_rng(0)

    def sb3_policy():
        return ActorCriticPolicy(
            venv.observation_space, venv.action_space, lambda _: 1e-3, net_arch=[128, 128]
        )

    learner, expert = sb3_policy(), sb3_policy()
    collector = InteractiveTrajectoryCollector(
        venv=venv,
        get_robot_acts=lambda obs: learner.predict(obs)[0],
        beta=0.5,
        save_dir=tempfile.mkdtemp(),
        rng=rng,
    )

    def run() -> None:
        rollout.generate_trajectories(
            policy=expert,
            venv=collector,
            sample_until=rollout.make_min_timesteps(args.steps),
            rng=rng,
        )

    return run


if args.worker:  # imitation's side, in its own venv: one timed round per line read
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    run = imitation_round_fn()
    run()  # warm-up
    print("ready", flush=True)
    for _ in sys.stdin:
        start = time.perf_counter()
        run()
        print((time.perf_counter() - start) / args.steps, flush=True)
    sys.exit(0)

import torch  # noqa: E402

from torchrl_upms._utils.allocator import keep_freed_memory  # noqa: E402
from torchrl_upms.collectors.interactive import InteractiveCollector  # noqa: E402
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher  # noqa: E402
from torchrl_upms.modules.explorers import make_explorer  # noqa: E402
from torchrl_upms.modules.models import make_state_learner  # noqa: E402
from torchrl_upms.trainers.algorithms import make_algorithm  # noqa: E402

keep_freed_memory()  # reuse freed activations (no page faults per step)
if args.threads:
    torch.set_num_threads(args.threads)
torch.manual_seed(0)


def ours(algorithm: str):
    """A function collecting ``args.steps`` steps with this library's collector."""
    env = make_pendulum_env()
    env.set_seed(0)
    policy = make_algorithm(algorithm).make_policy(
        make_pendulum_teacher(sticky=True),
        make_state_learner(3, action_dim=1, hidden=(128, 128)),
        make_explorer("uniform", env.action_spec),
        observation_spec=env.observation_spec_unbatched,
        action_spec=env.full_action_spec_unbatched[env.action_key],
    )
    collector = InteractiveCollector(env, policy, horizon=args.steps)
    counter = iter(range(1, 10**9))

    def run() -> None:
        for _ in collector.episode(next(counter)):  # episode >= 1: the rule, not the teacher
            pass

    return run


def imitation_worker():
    """imitation's side in a subprocess (its venv), or None where it cannot import it."""
    python = args.imitation_python or sys.executable
    probe = subprocess.run([python, "-c", "import imitation"], capture_output=True)
    if probe.returncode != 0:
        return None
    command = [python, __file__, "--worker", "--steps", str(args.steps)]
    if args.threads:
        command += ["--threads", str(args.threads)]
    proc = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    while proc.stdout.readline().strip() != "ready":
        pass

    def run() -> float:
        proc.stdin.write("go\n")
        proc.stdin.flush()
        return float(proc.stdout.readline())

    return proc, run


candidates = {"ours, DAgger": ours("dagger"), "ours, UPMS": ours("upms")}
for fn in candidates.values():
    fn()  # warm-up
worker = imitation_worker()
times: dict[str, list[float]] = {name: [] for name in [*candidates, "imitation, DAgger"]}
for _ in range(args.rounds):  # interleaved: a slow spell of the machine hits all alike
    for name, fn in candidates.items():
        start = time.perf_counter()
        fn()
        times[name].append((time.perf_counter() - start) / args.steps)
    if worker is not None:
        times["imitation, DAgger"].append(worker[1]())
if worker is not None:
    worker[0].stdin.close()
    worker[0].wait()
us = {name: 1e6 * statistics.median(t) for name, t in times.items() if t}

print(
    f"# Pendulum-v1, one env, collection per step ({platform.machine()}, "
    f"{torch.get_num_threads()} torch threads, torch {torch.__version__})\n"
)
print("| collector | us per env step |")
print("|---|---|")
for name, value in us.items():
    print(f"| {name} | {value:,.0f} |")
if worker is None:
    print("\nimitation is not importable (see --imitation-python): goal not measured.")
else:
    ref = us["imitation, DAgger"]
    met = "met" if us["ours, DAgger"] <= ref else "not met"
    print(
        f"\ngoal: one-env collection per step <= imitation's: {us['ours, DAgger']:,.0f} vs "
        f"{ref:,.0f} us ({us['ours, DAgger'] / ref:.1f}x), {met}"
    )
