"""RayBatchedEnv: a fleet's robots in Ray actors, its policy and allocation here.

Real actors on a local loopback cluster (the ray extra), real ``kill -9`` of an actor.
"""

import os
import signal
import subprocess
import sys
import tempfile

import pytest
import torch

from torchrl_upms.envs.pendulum import make_pendulum_base, make_pendulum_teacher
from torchrl_upms.fleet import FleetTeacher, with_fleet_state
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.modules.teachers import with_teacher_state
from torchrl_upms.trainers.trainer import InteractiveTrainer

pytestmark = [pytest.mark.ray, pytest.mark.timeout(300)]
ray = pytest.importorskip("ray", reason="ray (the ray extra) is not installed in this venv")

from torchrl_upms.collectors.local_ray import start_local_ray  # noqa: E402
from torchrl_upms.envs.ray_batched import RayBatchedEnv, RemoteRobotsDied  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    with tempfile.TemporaryDirectory(prefix="ray-") as tmp:
        start_local_ray(2, temp_dir=tmp, memory=1 << 29)
        try:
            yield
        finally:
            ray.shutdown()


def actions(n: int, steps: int) -> torch.Tensor:
    return torch.linspace(-2, 2, n * steps).reshape(steps, n, 1)


class TestRayBatchedEnv:
    @pytest.mark.parametrize("workers", [1, 2])
    def test_same_robots_as_the_local_env(self, cluster, workers):
        local, remote = make_pendulum_base(4), RayBatchedEnv(make_pendulum_base, 4, workers)
        try:
            assert remote.batch_size == local.batch_size
            assert remote.full_observation_spec == local.full_observation_spec
            assert remote.full_action_spec == local.full_action_spec
            outs = []
            for env in (local, remote):
                env.set_seed(7)
                td, rows = env.reset(), []
                for a in actions(4, 5):
                    td = env.step(td.set("action", a))
                    rows.append(td.get("next").clone())
                    td = td.get("next")
                outs.append(torch.stack(rows, 1))
            for key in ("observation", "reward", "done"):
                assert torch.equal(outs[0].get(key), outs[1].get(key)), key
        finally:
            remote.close()

    def test_bad_arguments(self, cluster):
        with pytest.raises(ValueError, match="num_envs=5 does not split into num_workers=2"):
            RayBatchedEnv(make_pendulum_base, 5, 2)
        with pytest.raises(TypeError, match="make_env"):
            RayBatchedEnv("Pendulum-v1", 4, 2)
        with pytest.raises(ValueError, match=r"built an env of batch \(\); RayBatchedEnv needs"):
            RayBatchedEnv(make_pendulum_base, 2, 2)  # one robot per actor: a GymEnv of batch ()

    def test_no_cluster_is_named(self):
        code = (
            "from torchrl_upms.envs.ray_batched import RayBatchedEnv\n"
            "from torchrl_upms.envs.pendulum import make_pendulum_base\n"
            "RayBatchedEnv(make_pendulum_base, 4, 2)\n"
        )
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert out.returncode != 0
        assert "needs a running Ray cluster: call ray.init first" in out.stderr

    def test_a_killed_actor_is_named(self, cluster):
        env = RayBatchedEnv(make_pendulum_base, 4, 2, timeout=30)
        try:
            td = env.reset()
            pid = env.worker_pids()[1]
            os.kill(pid, signal.SIGKILL)
            with pytest.raises(
                RemoteRobotsDied, match=r"Ray actor 1 \(robots 2-3\) while stepping"
            ):
                env.step(td.set("action", torch.zeros(4, 1)))
        finally:
            env.close()


def fleet_run(remote: bool, tmp) -> list[dict]:
    torch.manual_seed(0)
    learner = make_state_learner(3, action_dim=1, hidden=(32, 32))  # before any env: the
    # local env's construction draws from torch's generator, the actors' do not
    base = RayBatchedEnv(make_pendulum_base, 8, 2) if remote else make_pendulum_base(8)
    env = with_teacher_state(base)
    env.set_seed(3)  # an env instance is seeded by its maker (the trainer seeds factories)
    fleet = FleetTeacher(
        make_pendulum_teacher(sticky=True),
        num_robots=8,
        num_teachers=2,
        priority="upms",
        violation_key=None,
        action_spec=env.action_spec_unbatched,
        seed=0,
    )
    trainer = InteractiveTrainer(
        with_fleet_state(env, fleet),
        fleet,
        learner,
        "upms-ne",
        episodes=3,
        horizon=40,
        epochs=2,
        seed=0,
        progress=False,
        log_dir=str(tmp),
    )
    try:
        return trainer.train()
    finally:
        trainer.close()


class TestFleetOverRay:
    def test_same_seed_same_counts_as_the_local_fleet(self, cluster, tmp_path):
        local, remote = fleet_run(False, tmp_path / "a"), fleet_run(True, tmp_path / "b")
        names = (
            "interventions",
            "learner_steps",
            "reward",
            "loss",
            "fleet_human_actions",
            "fleet_rohe",
            "fleet_utilisation",
            "rows_added",
        )
        assert [[r[k] for k in names] for r in local] == [[r[k] for k in names] for r in remote]
        assert local[1]["learner_steps"] > 0 and local[0]["fleet_human_actions"] == 2 * 40
