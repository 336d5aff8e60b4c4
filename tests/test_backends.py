"""The collector and trainer on TorchRL's process and Ray backends (Pendulum-v1).

The env and policy pieces come from importable modules (``torchrl_upms.envs.pendulum``):
workers unpickle them. Ray tests are marked ``ray`` and need the ``ray`` extra.
"""

import functools
import tempfile
import time

import pytest
import torch
from torch import nn
from torchrl.envs import SerialEnv

from torchrl_upms import BackendConfig, InteractiveTrainer, MCDropoutUncertainty, keys
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.collectors.local_ray import start_local_ray
from torchrl_upms.envs.make import make_env, make_teacher
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.trainers.algorithms import make_algorithm
from torchrl_upms.trainers.tally import EPISODE_METRICS, RETURN_METRICS, EpisodeTally

HORIZON = 40


def make_serial_pendulums() -> SerialEnv:
    return SerialEnv(2, make_pendulum_env)


def deterministic_learner(seed: int = 0) -> MCDropoutUncertainty:
    """No dropout: the learner's action is a pure function of its weights."""
    torch.manual_seed(seed)
    net = nn.Sequential(nn.Linear(3, 32), nn.Tanh(), nn.Linear(32, 1))
    return MCDropoutUncertainty(net, num_samples=2, require_dropout=False)


def make_policy(learner, name: str = "upms-ne"):
    return make_algorithm(name).make_policy(make_pendulum_teacher(sticky=True), learner, None)


def check_learner_matches(collector, learner) -> None:
    """The workers' learner actions equal this process's learner on the same observations."""
    batches = list(collector.episode(5))
    for batch in batches:
        with torch.no_grad():
            local = learner.predict(*[batch.get(key) for key in learner.in_keys])
        torch.testing.assert_close(batch.get(keys.LEARNER_ACTION), local)


@pytest.mark.e2e
@pytest.mark.timeout(300)
class TestProcessBackend:
    def test_same_metric_keys_and_counts_as_direct(self):
        results = {}
        for backend in ("direct", "process"):
            learner = deterministic_learner()
            env = make_serial_pendulums if backend == "direct" else make_pendulum_env
            collector = InteractiveCollector(
                env, make_policy(learner), horizon=HORIZON, backend=BackendConfig(backend), seed=0
            )
            try:
                results[backend] = [EpisodeTally.over(collector.episode(e)) for e in range(2)]
            finally:
                collector.shutdown()
        direct, process = results["direct"], results["process"]
        for d, p in zip(direct, process, strict=True):
            assert d.keys() == p.keys() == {*EPISODE_METRICS, *RETURN_METRICS}
            assert d["frames"] == p["frames"] == 2 * HORIZON
            assert d["safety_violations"] is p["safety_violations"] is None
            total = p["teacher_steps"] + p["learner_steps"] + p["explorer_steps"]
            assert total == p["frames"]
        # Episode 0 is the teacher's everywhere, on both backends: the schedule reached the
        # workers; in episode 1 the learner drives somewhere (the same rule on both).
        assert direct[0]["interventions"] == process[0]["interventions"] == 2 * HORIZON
        assert direct[1]["learner_steps"] > 0 and process[1]["learner_steps"] > 0

    def test_trainer_weights_reach_workers(self, tmp_path):
        learner = deterministic_learner()
        trainer = InteractiveTrainer(
            make_pendulum_env,
            make_pendulum_teacher(sticky=True),
            learner,
            "upms-ne-sl",
            episodes=3,
            horizon=HORIZON,
            epochs=2,
            backend=BackendConfig("process", num_collectors=2),
            log_dir=tmp_path,
            progress=False,
        )
        before = [p.detach().clone() for p in learner.parameters()]
        try:
            rows = trainer.train()
            assert [r["frames"] for r in rows] == [2 * HORIZON] * 3
            assert rows[0]["interventions"] == 2 * HORIZON
            assert len(trainer.dataset) == sum(r["rows_added"] for r in rows)
            assert any(
                not torch.equal(a, b) for a, b in zip(before, learner.parameters(), strict=True)
            )
            check_learner_matches(trainer._collector, learner)
        finally:
            trainer.close()

    def test_rule_models_reach_workers(self, tmp_path):
        """SafeDAgger's classifier lives in the policy: each episode's weight sync carries it."""
        trainer = InteractiveTrainer(
            make_pendulum_env,
            make_pendulum_teacher(sticky=True),
            deterministic_learner(),
            "safe-dagger",
            episodes=2,
            horizon=HORIZON,
            epochs=1,
            backend=BackendConfig("process", num_collectors=2),
            log_dir=tmp_path,
            progress=False,
        )
        try:
            trainer.train()
            net = trainer.policy.classifier.net
            for bias, source in ((5.0, keys.SOURCE_TEACHER), (-5.0, keys.SOURCE_LEARNER)):
                with torch.no_grad():
                    for p in net.parameters():
                        p.zero_()
                    net[-1].bias.fill_(bias)  # c(s) = sigmoid(bias) everywhere
                batches = list(trainer._collector.episode(5))
                sources = torch.cat([b.get(keys.MIX_SOURCE).flatten() for b in batches])
                assert bool((sources == source).all()), (bias, sources.unique())
        finally:
            trainer.close()

    @pytest.mark.slow
    def test_same_seed_same_result(self, tmp_path):
        def run() -> list[dict]:
            torch.manual_seed(5)  # the learner's init
            net = nn.Sequential(nn.Linear(3, 32), nn.ReLU(), nn.Dropout(0.1), nn.Linear(32, 1))
            trainer = InteractiveTrainer(
                make_pendulum_env,
                make_pendulum_teacher(sticky=True),
                MCDropoutUncertainty(net, num_samples=5),  # dropout runs in the workers
                "upms-ne",
                episodes=2,
                horizon=HORIZON,
                epochs=1,
                backend=BackendConfig("process"),
                log_dir=tmp_path,
                progress=False,
            )
            try:
                return trainer.train()
            finally:
                trainer.close()

        assert run() == run()

    @pytest.mark.slow
    def test_resume_keeps_every_aggregated_row(self, tmp_path):
        def trainer(episodes: int) -> InteractiveTrainer:
            return InteractiveTrainer(
                make_pendulum_env,
                make_pendulum_teacher(sticky=True),
                deterministic_learner(),
                "upms-ne-sl",
                episodes=episodes,
                horizon=HORIZON,
                epochs=1,
                backend=BackendConfig("process"),
                checkpoint_dir=tmp_path / "ckpt",
                log_dir=tmp_path,
                progress=False,
            )

        first = trainer(2)
        try:
            first.train()
            kept = first.dataset.all()
        finally:
            first.close()
        resumed = trainer(3)
        try:
            rows = resumed.train(resume=True)
        finally:
            resumed.close()
        assert [r["episode"] for r in rows] == [0, 1, 2]
        assert len(resumed.dataset) == len(kept) + rows[2]["rows_added"]
        again = resumed.dataset.all()[: len(kept)]
        torch.testing.assert_close(again[keys.LABEL], kept[keys.LABEL])

    def test_bad_arguments(self):
        policy = make_policy(deterministic_learner())
        with pytest.raises(ValueError, match="backend='threads' is not one of"):
            BackendConfig("threads")
        with pytest.raises(ValueError, match="num_collectors must be >= 1, got 0"):
            BackendConfig("process", num_collectors=0)
        with pytest.raises(ValueError, match="options need backend='process' or 'ray'"):
            BackendConfig("direct", options={"remote_configs": {}})
        with pytest.raises(TypeError, match="needs an env factory"):
            process = BackendConfig("process")
            InteractiveCollector(make_pendulum_env(), policy, horizon=4, backend=process)
        with pytest.raises(TypeError, match="needs an env factory"):
            InteractiveTrainer(
                make_pendulum_env(),
                make_pendulum_teacher(),
                deterministic_learner(),
                "upms",
                backend=BackendConfig("ray"),
                log_dir=tempfile.mkdtemp(),
            )

    def test_start_poses_need_the_direct_backend(self):
        collector = InteractiveCollector(
            make_pendulum_env,
            make_policy(deterministic_learner()),
            horizon=4,
            backend=BackendConfig("process"),
        )
        try:
            with pytest.raises(ValueError, match="start_poses were given"):
                next(collector.episode(0, start_poses=torch.zeros(2, 3)))
        finally:
            collector.shutdown()


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray", reason="ray (the ray extra) is not installed in this venv")
    with tempfile.TemporaryDirectory(prefix="ray-") as tmp:
        options = start_local_ray(2, temp_dir=tmp, memory=1 << 30)
        try:
            yield ray, options
        finally:
            ray.shutdown()


def wait_for_free_cpus(ray, cpus: int, timeout: float = 30.0) -> bool:
    """Ray frees an actor's resources shortly after it exits."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if ray.available_resources().get("CPU", 0) == cpus:
            return True
        time.sleep(0.2)
    return False


@pytest.mark.ray
@pytest.mark.timeout(400)
class TestRayBackend:
    def test_keys_weights_schedule_and_shutdown(self, ray_cluster):
        ray, options = ray_cluster
        learner = deterministic_learner()
        policy = make_policy(learner)
        collector = InteractiveCollector(
            make_pendulum_env,
            policy,
            horizon=HORIZON,
            backend=BackendConfig("ray", num_collectors=2, options=options),
            seed=0,
        )
        try:
            first = EpisodeTally.over(collector.episode(0))
            assert first["frames"] == first["interventions"] == 2 * HORIZON
            assert first.keys() == {*EPISODE_METRICS, *RETURN_METRICS}
            batch = next(collector.episode(1))
            for key in (keys.MIX_SOURCE, keys.MIX_P_TEACHER, keys.TEACHER_QUERIED):
                assert key in batch.keys(True, True)
            # New weights reach the actors at the next episode.
            with torch.no_grad():
                learner.module[-1].bias.add_(1.0)
            check_learner_matches(collector, learner)
            assert ray.available_resources().get("CPU", 0) == 0  # the 2 actors
        finally:
            collector.shutdown()
        assert wait_for_free_cpus(ray, 2)  # the actors are gone

    def test_camera_learner_on_lane_following(self, ray_cluster):
        _, options = ray_cluster
        # A CNN learner (its weights received over torch.distributed by the actors) on the
        # built-in env, made in the actors by an importable factory.
        learner = make_camera_learner(dropout=0.0, num_samples=2)
        env_fn = functools.partial(make_env, "lane", num_envs=2, obs="camera", seed=0)
        policy = make_algorithm("upms-ne").make_policy(make_teacher("lane", "udem1"), learner, None)
        collector = InteractiveCollector(
            env_fn, policy, horizon=8, backend=BackendConfig("ray", options=options)
        )
        try:
            assert EpisodeTally.over(collector.episode(0))["interventions"] == 2 * 2 * 8
            with torch.no_grad():
                learner.module[-1].bias.add_(0.5)
            check_learner_matches(collector, learner)
        finally:
            collector.shutdown()

    def test_trainer_on_ray(self, ray_cluster, tmp_path):
        _, options = ray_cluster
        trainer = InteractiveTrainer(
            make_pendulum_env,
            make_pendulum_teacher(sticky=True),
            deterministic_learner(),
            "upms-ne-sl",
            episodes=2,
            horizon=HORIZON,
            epochs=1,
            backend=BackendConfig("ray", num_collectors=2, options=options),
            log_dir=tmp_path,
            progress=False,
        )
        try:
            rows = trainer.train()
        finally:
            trainer.close()
        assert [r["frames"] for r in rows] == [2 * HORIZON] * 2
        assert rows[1]["learner_steps"] > 0
        assert len(trainer.dataset) == sum(r["rows_added"] for r in rows)
