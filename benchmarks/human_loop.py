"""A person in the loop at one env: the per-step cost against a 30 Hz budget, and real-time drift.

Side by side in one run, one robot, the camera learner (MC dropout in the head), a scripted
input holding the takeover for 30 of every 90 steps:

1. the floor: ``policy(td)`` then ``env.step`` in a bare Python loop;
2. the library's teaching loop: the trainer with one env step per collector batch (what a
   person's run uses, so ESC can end an episode at any step), no view;
3. the same with the live view (SDL's dummy video driver: the drawing, not the screen's
   compositing);
4. the same paced to the env's frame rate (``RealTimePacing``): the measured periods.

    python benchmarks/human_loop.py                     # the built-in env, upms
    python benchmarks/human_loop.py --algorithm hg-dagger --steps 600
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import torch
from torchrl.envs.utils import step_mdp

from torchrl_upms.config import BackendConfig
from torchrl_upms.envs import make_env
from torchrl_upms.human.input import InputState, ScriptedInput
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.human.session import TeachingSession
from torchrl_upms.human.teacher import HumanTeacher
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--algorithm", default="upms")
parser.add_argument("--env", default="lane", choices=["lane", "duckietown"])
parser.add_argument("--steps", type=int, default=300)
parser.add_argument("--threads", type=int, default=None)
args = parser.parse_args()
if args.threads:
    torch.set_num_threads(args.threads)
steps = args.steps


def inputs() -> ScriptedInput:
    """Takeover held (steering left) for 30 of every 90 polls."""
    states = [
        InputState((-0.5, 0.0), takeover=True) if i % 90 >= 60 else InputState()
        for i in range(steps + 2)
    ]
    return ScriptedInput(states, when_done="neutral")


def bare_loop() -> float:
    """Seconds per step of policy + env.step, nothing else."""
    torch.manual_seed(0)
    env = make_env(args.env, "udem1", num_envs=1, obs="camera", seed=0)
    teacher = HumanTeacher(inputs(), CommandMapping.lane())
    algorithm = make_algorithm(args.algorithm)
    policy = algorithm.make_policy(teacher, make_camera_learner(), _explorer(env))
    policy.set_episode(1, steps)  # past the teacher-only episode: the rule decides
    td = env.reset()
    started = time.perf_counter()
    with torch.no_grad():
        for _ in range(steps):
            td = step_mdp(env.step(policy(td)))
    seconds = (time.perf_counter() - started) / steps
    env.close()
    return seconds


def _explorer(env):
    from torchrl_upms.modules.explorers import make_explorer

    return make_explorer("uniform", env.action_spec)


def teaching_loop(view: bool, pace: bool) -> tuple[float, TeachingSession]:
    """Seconds per step of episode 1 (the rule's) through the trainer, human settings."""
    torch.manual_seed(0)
    session = TeachingSession(inputs(), CommandMapping.lane(), view=view, pace=pace, horizon=steps)
    env = session.attach_env(make_env(args.env, "udem1", num_envs=1, obs="camera", seed=0))
    trainer = InteractiveTrainer(
        env,
        session.teacher,
        make_camera_learner(),
        args.algorithm,
        episodes=2,
        horizon=steps,
        epochs=0,
        log_dir=tempfile.mkdtemp(),
        progress=False,
        backend=BackendConfig(max_frames_per_batch=1),
    )
    session.attach_trainer(trainer)
    times = []
    trainer.register_episode_hook(lambda row: times.append(time.perf_counter()))
    trainer.train()
    trainer.close()
    session.close()
    return (times[1] - times[0]) / steps, session  # episode 1 alone (episode 0 + fit before)


floor = bare_loop()
loop, _ = teaching_loop(view=False, pace=False)
viewed, view_session = teaching_loop(view=True, pace=False)
paced, paced_session = teaching_loop(view=True, pace=True)
draw = statistics.median(view_session.view.draw_seconds)
drift = paced_session.pacing.drift()
budget = 1.0 / 30.0
device = "cpu" if not torch.cuda.is_available() else torch.cuda.get_device_name()
threads = torch.get_num_threads()
print(f"{args.env}, {args.algorithm}, camera, 1 env, {steps} steps, {threads} threads, {device}")
print("| loop | ms per step | of the 30 Hz budget (33.3 ms) |")
print("|---|---|---|")
for name, value in [
    ("policy + env.step (bare loop)", floor),
    ("teaching loop, no view", loop),
    ("teaching loop + live view", viewed),
]:
    print(f"| {name} | {1000 * value:.1f} | {100 * value / budget:.0f}% |")
print(f"| of which the view's drawing (median) | {1000 * draw:.1f} | {100 * draw / budget:.0f}% |")
print(
    f"| library overhead over the bare loop | {1000 * (viewed - floor):.1f} | "
    f"{100 * (viewed - floor) / budget:.0f}% |"
)
print(
    f"\npaced at {paced_session.pacing.frame_rate:.0f} Hz: {drift['steps']} periods, mean "
    f"{1000 * drift['mean_period_s']:.2f} ms (target {1000 * drift['target_period_s']:.2f}), "
    f"max {1000 * drift['max_period_s']:.1f} ms, {100 * drift['late_share']:.1f}% of steps "
    f"more than 10% late; wall per step {1000 * paced:.2f} ms"
)
met = viewed < budget
print(f"goal: teaching loop with view < 33.3 ms per step: {'met' if met else 'not met'}")
