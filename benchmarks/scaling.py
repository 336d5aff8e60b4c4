"""Frames/s of the UPMS collector with TorchRL's direct, process and Ray backends, one run.

For each env (LaneFollowingEnv with the camera; gymnasium's Pendulum-v1) the same number of
envs is driven by a direct collector (all envs in one batched env), by ``backend="process"``
(2 workers, half the envs each) and by ``backend="ray"`` (2 actors on a local cluster, half
each). Setup (collector construction and first weight sync; ``ray.init`` separately) is
timed apart from collection. Collection: UPMS's episode 1 rule (mixing, learner with MC
dropout, lazy teacher), ``--episodes`` episodes after one warm-up episode; weights are synced
before every episode, as in training. Ratios are against direct, from the same run.

    python benchmarks/scaling.py                 # needs the ray extra for the Ray rows
    python benchmarks/scaling.py --no-ray
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import tempfile
import time

import torch

from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.collectors.local_ray import start_local_ray
from torchrl_upms.config import BackendConfig
from torchrl_upms.envs.make import make_env, make_teacher
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.modules.explorers import UniformExplorer
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.tally import EpisodeTally


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--lane-envs", type=int, default=16, help="in total, all backends")
    parser.add_argument("--lane-horizon", type=int, default=128)
    parser.add_argument("--pendulum-envs", type=int, default=8, help="in total, all backends")
    parser.add_argument("--pendulum-horizon", type=int, default=200)
    parser.add_argument("--no-ray", action="store_true")
    args = parser.parse_args()

    cases = {
        "LaneFollowingEnv (camera 60x80)": (
            lambda n: functools.partial(make_env, "lane", num_envs=n, seed=0),
            lambda: make_teacher("lane", "udem1"),
            lambda: make_camera_learner(num_samples=25),
            args.lane_envs,
            args.lane_horizon,
        ),
        "Pendulum-v1": (
            lambda n: functools.partial(make_pendulum_env, num_envs=n),
            lambda: make_pendulum_teacher(sticky=True),
            lambda: make_state_learner(3, action_dim=1),
            args.pendulum_envs,
            args.pendulum_horizon,
        ),
    }
    backends = ["direct", "process"] + ([] if args.no_ray else ["ray"])

    ray_init_s, ray_options = None, None
    if "ray" in backends:
        started = time.perf_counter()
        ray_options = start_local_ray(2, temp_dir=tempfile.mkdtemp(prefix="ray-"))
        ray_init_s = time.perf_counter() - started

    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"torch {torch.__version__}, {torch.get_num_threads()} threads in the main process\n"
    )
    if ray_init_s is not None:
        print(f"ray.init (local, 2 CPUs): {ray_init_s:.1f} s\n")
    print("| env | backend | envs | setup (s) | frames/s | vs direct | shutdown (s) |")
    print("|---|---|---|---|---|---|---|")
    for label, (factory, teacher, learner, num_envs, horizon) in cases.items():
        direct_fps = None
        for backend in backends:
            torch.manual_seed(0)
            remote = backend != "direct"
            workers = 2 if remote else 1
            env_fn = factory(num_envs // workers)
            local = env_fn()
            explorer = UniformExplorer(local.action_spec)
            policy = make_algorithm("upms").make_policy(teacher(), learner(), explorer)
            options = ray_options if backend == "ray" else None
            started = time.perf_counter()
            collector = InteractiveCollector(
                env_fn if remote else local,
                policy,
                horizon=horizon,
                backend=BackendConfig(backend, num_collectors=workers, options=options),
                seed=0 if remote else None,
                local_env=local if remote else None,
            )
            if remote:
                collector.collector.update_policy_weights_()
            setup = time.perf_counter() - started
            try:
                EpisodeTally.over(collector.episode(1))  # warm-up
                frames = 0
                started = time.perf_counter()
                for _ in range(args.episodes):
                    frames += EpisodeTally.over(collector.episode(1))["frames"]
                fps = frames / (time.perf_counter() - started)
            finally:
                started = time.perf_counter()
                collector.shutdown()
                shutdown = time.perf_counter() - started
            direct_fps = direct_fps or fps
            print(
                f"| {label} | {backend} ({workers}) | {num_envs} | {setup:.1f} | {fps:,.0f} | "
                f"{fps / direct_fps:.2f}x | {shutdown:.1f} |",
                flush=True,
            )
    if ray_init_s is not None:
        import ray

        ray.shutdown()


if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
