"""The interactive learning loop end to end: collector, trainer, resume, learning."""

import pytest
import torch
from end_to_end import rule_params
from torchrl.envs import TransformedEnv

from torchrl_upms import keys, teacher_state_primer
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.config import TrainerConfig
from torchrl_upms.contracts import draw_start_poses
from torchrl_upms.envs import LaneEvalMetrics, load_map
from torchrl_upms.envs.lane.env import STATE_DIM, LaneFollowingEnv
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.modules.explorers import UniformExplorer
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.trainers.algorithms import algorithm_names, make_algorithm
from torchrl_upms.trainers.trainer import InteractiveTrainer


def lane_env(num_envs=1, obs="state", seed=0):
    return TransformedEnv(
        LaneFollowingEnv("udem1", num_envs=num_envs, obs=obs, seed=seed), teacher_state_primer()
    )


def trainer(
    tmp_path,
    algorithm,
    *,
    episodes=3,
    horizon=64,
    num_envs=1,
    obs="state",
    checkpoint=False,
    epochs=2,
    adam=False,
    **kwargs,
):
    torch.manual_seed(0)
    env = lane_env(num_envs, obs)
    learner = (
        make_state_learner(STATE_DIM) if obs == "state" else make_camera_learner(num_samples=5)
    )
    return InteractiveTrainer(
        env,
        PurePursuitTeacher(env.base_env.map),
        learner,
        algorithm,
        optimizer=torch.optim.Adam(learner.parameters(), lr=1e-3) if adam else None,
        episodes=episodes,
        horizon=horizon,
        epochs=epochs,
        log_dir=tmp_path / "logs",
        progress=False,
        checkpoint_dir=tmp_path / "ckpt" if checkpoint else None,
        **kwargs,
    )


class CountingExplorer(UniformExplorer):
    calls = 0

    def forward(self, td):
        CountingExplorer.calls += 1
        return super().forward(td)


class TestProtocol:
    @pytest.mark.parametrize("num_envs", [1, 3])
    def test_supervised_interventions(self, tmp_path, num_envs):
        t = trainer(tmp_path, "supervised", episodes=3, horizon=40, num_envs=num_envs)
        rows = t.train()
        t.close()
        assert [r["interventions"] for r in rows] == [40 * num_envs] * 3
        assert sum(r["interventions"] for r in rows) == 3 * 40 * num_envs  # episodes x horizon
        assert len(t.dataset) == 3 * 40 * num_envs

    def test_upms_ne_never_runs_the_explorer(self, tmp_path):
        CountingExplorer.calls = 0
        env = lane_env()
        t = trainer(tmp_path, "upms-ne", episodes=3, explorer=CountingExplorer(env.action_spec))
        rows = t.train()
        t.close()
        assert t.policy.explorer is None
        assert CountingExplorer.calls == 0
        assert all(r["explorer_steps"] == 0 for r in rows)

    def test_upms_explores_with_the_confidence_weight(self, tmp_path):
        CountingExplorer.calls = 0
        env = lane_env()
        algo = make_algorithm("upms", explore_weight="confidence")
        t = trainer(tmp_path, algo, episodes=3, explorer=CountingExplorer(env.action_spec))
        rows = t.train()
        t.close()
        assert CountingExplorer.calls > 0 and sum(r["explorer_steps"] for r in rows) > 0

    def test_self_labels_only_without_teacher_label(self, tmp_path):
        t = trainer(tmp_path, "upms-ne-sl", episodes=3, horizon=128)
        t.train()
        t.close()
        rows = t.dataset.all()
        self_rows = rows[keys.LABEL_SOURCE].flatten() == 1
        assert self_rows.any() and (~self_rows).any()
        assert (rows[keys.EPISODE][self_rows] > 0).all()  # episode 0 is the teacher's
        plain = trainer(tmp_path / "b", "upms-ne", episodes=3, horizon=128)
        plain.train()
        plain.close()
        assert (plain.dataset.all()[keys.LABEL_SOURCE] == 0).all()

    def test_aggrevate_aggregates_only_teacher_steps(self, tmp_path):
        t = trainer(tmp_path, "aggrevate", episodes=3, horizon=64)
        collected = []
        t._collector = InteractiveCollector(t.env, t.policy, horizon=64)
        for episode in range(3):
            for batch in t._collector.episode(episode):
                collected.append(batch)
                t.dataset.extend(batch, episode)
        t.close()
        teacher_steps = sum(int((b[keys.MIX_SOURCE] == 0).sum()) for b in collected)
        assert len(t.dataset) == teacher_steps
        assert sum(int((b[keys.MIX_SOURCE] == 2).sum()) for b in collected) == 2  # t, per ep>0

    def test_same_start_poses_for_every_algorithm(self, tmp_path):
        a = trainer(tmp_path / "a", "dagger", num_envs=2)
        b = trainer(tmp_path / "b", "upms", num_envs=2)
        for episode in range(3):
            assert torch.equal(a.start_poses(episode), b.start_poses(episode))
        assert not torch.equal(a.start_poses(0), a.start_poses(1))


class TestEndToEnd:
    @pytest.mark.parametrize("name", rule_params(algorithm_names()))
    def test_three_short_episodes(self, tmp_path, name):
        t = trainer(
            tmp_path,
            name,
            episodes=3,
            horizon=48,
            num_envs=2,
            eval_env=LaneFollowingEnv(num_envs=2, obs="state", seed=5),
            eval_metrics=LaneEvalMetrics(load_map("udem1")),
            eval_horizon=32,
        )
        rows = t.train()
        t.close()
        assert [r["episode"] for r in rows] == [0, 1, 2]
        for r in rows:
            assert r["frames"] == 96 and r["safety_violations"] is not None
            assert r["eval_out_of_bounds"] is not None and r["eval_laps"] is not None
        assert len(t.dataset) == sum(r["rows_added"] for r in rows)
        assert (tmp_path / "logs").exists()

    def test_camera(self, tmp_path):
        t = trainer(tmp_path, "upms", episodes=2, horizon=32, obs="camera")
        rows = t.train()
        t.close()
        assert rows[0]["interventions"] == 32
        assert t.dataset.all()["pixels"].dtype == torch.uint8


class TestResume:
    def test_resume_equals_uninterrupted(self, tmp_path):
        full = trainer(tmp_path / "full", "upms-ne-sl", episodes=4, horizon=64, num_envs=2)
        expected = full.train()
        full.close()

        first = trainer(
            tmp_path / "cut", "upms-ne-sl", episodes=2, horizon=64, num_envs=2, checkpoint=True
        )
        first.train()
        first.close()
        resumed = trainer(
            tmp_path / "cut", "upms-ne-sl", episodes=4, horizon=64, num_envs=2, checkpoint=True
        )
        got = resumed.train(resume=True)
        resumed.close()

        assert len(got) == 4
        for a, b in zip(expected, got, strict=True):
            for key in ("interventions", "safety_violations", "penalties", "dataset_size", "loss"):
                assert a[key] == b[key], (a["episode"], key)
        assert len(resumed.dataset) == len(full.dataset)  # no aggregated row lost
        torch.testing.assert_close(
            resumed.dataset.all()[keys.LABEL], full.dataset.all()[keys.LABEL], rtol=0, atol=0
        )
        for p, q in zip(full.learner.parameters(), resumed.learner.parameters(), strict=True):
            assert torch.equal(p, q)

    def test_checkpoint_of_another_algorithm_is_refused(self, tmp_path):
        first = trainer(tmp_path, "upms", episodes=1, horizon=32, checkpoint=True)
        first.train()
        first.close()
        other = trainer(tmp_path, "dagger", episodes=2, horizon=32, checkpoint=True)
        with pytest.raises(ValueError, match="'upms', not 'dagger'"):
            other.train(resume=True)
        other.close()


class TestLearning:
    @pytest.mark.slow
    def test_upms_ne_sl_learner_leaves_the_road_less(self, tmp_path):
        eval_env = LaneFollowingEnv("udem1", num_envs=8, obs="state", seed=3)
        t = trainer(tmp_path, "upms-ne-sl", episodes=4, horizon=256, num_envs=2)
        # An untrained learner barely moves (and so never leaves the road): give its speed
        # output the teacher's speed, so that before training it drives but steers blindly.
        with torch.no_grad():
            t.learner.module[-1].bias[0] = 0.52
        poses = draw_start_poses(eval_env, t.config.eval_seed)
        laps = LaneEvalMetrics(eval_env.map)
        before = evaluate(t.learner, eval_env, horizon=256, start_poses=poses, metrics=laps)
        assert before["eval_out_of_bounds"] >= 1
        t.train()
        t.close()
        after = evaluate(t.learner, eval_env, horizon=256, start_poses=poses, metrics=laps)
        assert after["eval_out_of_bounds"] < before["eval_out_of_bounds"]
        assert after["eval_laps"] > 0.3


class TestOtherEnvs:
    def test_env_without_safety_keys_reports_them_unavailable(self, tmp_path):
        torch.manual_seed(0)
        env = make_pendulum_env()
        t = InteractiveTrainer(
            env,
            make_pendulum_teacher(sticky=True),
            make_state_learner(3, action_dim=1),
            "upms-ne",
            episodes=2,
            horizon=50,
            epochs=1,
            log_dir=tmp_path,
            progress=False,
        )
        rows = t.train()
        t.close()
        assert rows[0]["interventions"] == 50
        assert all(r["penalties"] is None and r["safety_violations"] is None for r in rows)
        assert t.start_poses(0) is None


class TestBatchedEnvs:
    def test_serial_env_of_lane_envs(self, tmp_path):
        from torchrl.envs import SerialEnv

        from torchrl_upms.contracts import find_start_pose_env

        envs = SerialEnv(2, lambda: LaneFollowingEnv(num_envs=1, obs="state", seed=1))
        assert find_start_pose_env(envs) is None  # no recursion into the workers
        assert find_start_pose_env(lane_env()) is not None
        learner = make_state_learner(STATE_DIM)
        result = evaluate(learner, envs, horizon=8)
        assert result["eval_out_of_bounds"] is not None and "eval_laps" not in result
        envs.close()


class TestWarmStartAndRounds:
    """``teacher_episodes``, ``fit_every`` and ``refit`` (HG-DAgger as its reference runs it);
    the defaults are the paper's protocol (the golden run's counts)."""

    @pytest.mark.parametrize(
        "episodes, warm, every, due",
        [
            (4, 1, 1, [0, 1, 2, 3]),
            (10, 6, 1, [5, 6, 7, 8, 9]),
            (10, 3, 2, [2, 4, 6, 8, 9]),
            (5, 5, 2, [4]),
            (3, 5, 1, [2]),  # a warm start longer than the run: trained after the last episode
        ],
    )
    def test_fit_schedule(self, episodes, warm, every, due):
        config = TrainerConfig(episodes=episodes, teacher_episodes=warm, fit_every=every)
        assert [e for e in range(episodes) if config.fit_due(e)] == due

    @pytest.mark.parametrize(
        "field, value",
        [("teacher_episodes", 0), ("fit_every", 0), ("refit", "again"), ("fit_every", 1.5)],
    )
    def test_bad_values_are_named(self, field, value):
        with pytest.raises((ValueError, TypeError), match=f"TrainerConfig.{field}"):
            TrainerConfig(**{field: value})

    def test_warm_start_and_rounds_in_a_run(self, tmp_path):
        rows = trainer(
            tmp_path,
            "hg-dagger",
            episodes=5,
            horizon=16,
            num_envs=2,
            teacher_episodes=2,
            fit_every=2,
        ).train()
        steps = 2 * 16
        assert [r["teacher_steps"] for r in rows[:2]] == [steps, steps]  # the warm start
        assert [r["rows_added"] for r in rows[:2]] == [steps, steps]  # all of it labelled
        assert [r["loss"] is not None for r in rows] == [False, True, False, True, True]

    @pytest.mark.parametrize("refit, changed", [("warm", False), ("scratch", True)])
    def test_refit_from_scratch_draws_new_weights(self, tmp_path, refit, changed):
        run = trainer(tmp_path, "hg-dagger", episodes=2, horizon=8, refit=refit, epochs=0)
        before = [p.detach().clone() for p in run.learner.parameters()]
        run.train()
        after = list(run.learner.parameters())
        assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True)) is changed

    @pytest.mark.parametrize("refit, steps", [("warm", 4), ("scratch", 2)])
    def test_refit_from_scratch_clears_the_optimizer(self, tmp_path, refit, steps):
        run = trainer(tmp_path, "hg-dagger", episodes=2, horizon=8, refit=refit, adam=True)
        run.train()  # <= 16 rows, batch 32, 2 epochs: 2 Adam steps a fit
        assert {int(s["step"]) for s in run.optimizer.state.values()} == {steps}


class TestThreads:
    """``TrainerConfig.threads``: one torch thread while the run trains by default, torch's own
    setting again when ``train()`` returns."""

    @pytest.mark.parametrize("threads, during", [(1, 1), (2, 2), (None, 3)])
    def test_threads_while_training(self, tmp_path, threads, during):
        before = torch.get_num_threads()
        torch.set_num_threads(3)
        try:
            run = trainer(tmp_path, "upms-ne", episodes=1, horizon=8, threads=threads)
            seen = []
            run.register_training_hook(lambda done, total: seen.append(torch.get_num_threads()))
            run.train()
            assert set(seen) == {during} and torch.get_num_threads() == 3
        finally:
            torch.set_num_threads(before)

    def test_bad_threads_are_named(self):
        with pytest.raises(ValueError, match="TrainerConfig.threads"):
            TrainerConfig(threads=0)
