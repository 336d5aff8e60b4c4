"""A dead process worker ends the run with an error naming it, at every phase: killed with
SIGKILL for real while the trainer trains (workers idle), while they collect, and at reset."""

import functools
import os
import signal
import threading
import time

import pytest
from torchrl.envs import Transform

from torchrl_upms import BackendConfig
from torchrl_upms._utils.compat import collector_worker_processes
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.collectors.workers import WorkerDied, watch_workers
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.algorithms import make_algorithm

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


class SlowReset(Transform):
    """Each reset takes ``seconds`` (room to kill a worker in the middle of one)."""

    def __init__(self, seconds: float):
        super().__init__(in_keys=[], out_keys=[])
        self.seconds = seconds

    def _reset(self, tensordict, tensordict_reset):
        time.sleep(self.seconds)
        return tensordict_reset


def slow_reset_pendulums(num_envs: int = 2, seconds: float = 0.0):
    env = make_pendulum_env(num_envs=num_envs)
    env.append_transform(SlowReset(seconds))
    return env


def collector(horizon: int, reset_seconds: float = 0.0) -> InteractiveCollector:
    policy = make_algorithm("upms-ne").make_policy(
        make_pendulum_teacher(sticky=True), make_state_learner(3, action_dim=1), None
    )
    factory = functools.partial(slow_reset_pendulums, seconds=reset_seconds)
    backend = BackendConfig(backend="process", num_collectors=2, max_frames_per_batch=4)
    return InteractiveCollector(factory, policy, horizon=horizon, backend=backend, seed=0)


def kill_later(pid: int, seconds: float) -> threading.Timer:
    timer = threading.Timer(seconds, os.kill, (pid, signal.SIGKILL))
    timer.start()
    return timer


def run_until_error(col: InteractiveCollector, episode: int) -> tuple[WorkerDied, float]:
    started = time.time()
    with pytest.raises(WorkerDied) as err:
        for _ in col.episode(episode):
            pass
    return err.value, time.time() - started


class TestDeadWorkers:
    def test_killed_while_the_trainer_trains(self):
        col = collector(horizon=8)
        try:
            list(col.episode(0))
            victim = collector_worker_processes(col.collector)[1]
            os.kill(victim.pid, signal.SIGKILL)  # the workers idle: the trainer's training phase
            victim.join(10)
            err, took = run_until_error(col, 1)
            assert f"worker 1 (pid {victim.pid}) was killed by SIGKILL" in str(err)
            assert "sending the weights" in str(err) and took < 30
        finally:
            col.shutdown()

    @pytest.mark.parametrize(
        "phase, horizon, reset_seconds, worker",
        [
            ("while collecting", 4000, 0.0, 0),  # ~1000 batches: killed in the middle
            ("at reset", 8, 3.0, 1),  # killed inside a 3 s reset
        ],
    )
    def test_killed_during_the_episode(self, phase, horizon, reset_seconds, worker):
        col = collector(horizon=horizon, reset_seconds=reset_seconds)
        try:
            victim = collector_worker_processes(col.collector)[worker]
            timer = kill_later(victim.pid, 1.0)
            err, took = run_until_error(col, 0)
            timer.join()
            assert f"worker {worker} (pid {victim.pid}) was killed by SIGKILL" in str(err)
            assert took < 31
        finally:
            col.shutdown()


def test_watch_interrupts_a_blocked_wait():
    """The watch interrupts a wait that would never end by itself (a real dead process)."""
    import multiprocessing as mp

    proc = mp.get_context("spawn").Process(target=time.sleep, args=(1.0,))
    proc.start()
    blocker = threading.Event()
    started = time.time()
    with pytest.raises(WorkerDied, match="exited with code 0 while waiting"):
        with watch_workers([proc], "while waiting", interval=0.1):
            blocker.wait()  # never set
    assert time.time() - started < 10
