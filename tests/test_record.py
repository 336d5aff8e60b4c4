"""The episode record: every collected row of real runs, read back as trajectories; resumed
runs (a real kill -9 mid-episode included) record what an uninterrupted run records."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from torchrl_upms import keys
from torchrl_upms.cli.flags import add_flags, from_flags
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.data import load_record
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.record.episodes import EpisodeRecord
from torchrl_upms.trainers.trainer import InteractiveTrainer

HORIZON, NUM_ENVS = 16, 2


def trainer(ckpt: Path, episodes: int, algorithm: str = "upms-ne-sl", **kw) -> InteractiveTrainer:
    torch.manual_seed(0)
    env = make_env("lane", "udem1", num_envs=NUM_ENVS, obs="state", seed=0)
    return InteractiveTrainer(
        env,
        make_teacher("lane", "udem1"),
        make_state_learner(7),
        algorithm,
        episodes=episodes,
        horizon=HORIZON,
        epochs=1,
        log_dir=str(ckpt.parent / "logs"),
        checkpoint_dir=str(ckpt),
        progress=False,
        backend=BackendConfig(max_frames_per_batch=8),  # 4 batches an episode
        **kw,
    )


def run(ckpt: Path, episodes: int, resume: bool = False, **kw) -> InteractiveTrainer:
    t = trainer(ckpt, episodes, **kw)
    try:
        t.train(resume=resume)
    finally:
        t.close()
    return t


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    ckpt = tmp_path_factory.mktemp("full") / "ck"
    return ckpt, run(ckpt, 3)


def assert_same_record(a: Path, b: Path) -> None:
    ra, rb = load_record(a), load_record(b)
    assert len(ra) == len(rb) and ra.meta.pop("run_id") != rb.meta.pop("run_id")  # two runs
    assert ra.meta == rb.meta  # every committed append's rows and checksums alike
    sa, sb = ra.steps(), rb.steps()
    assert set(sa.keys(True, True)) == set(sb.keys(True, True))
    for key in sa.keys(True, True):
        assert torch.equal(sa.get(key), sb.get(key)), key
    for ta, tb in zip(ra.trajectories(), rb.trajectories(), strict=True):
        assert (ta == tb).all()


class TestRows:
    def test_every_row_of_every_env(self, full):
        ckpt, _ = full
        record = load_record(ckpt)
        assert len(record) == 3 * HORIZON * NUM_ENVS
        steps = record.steps()
        for key in (
            keys.ACTION,
            keys.MIX_SOURCE,
            keys.TEACHER_ACTION,
            keys.TEACHER_QUERIED,
            keys.LEARNER_ACTION,
            keys.TEACHER_UNCERTAINTY,
            keys.LEARNER_UNCERTAINTY,
            keys.MIX_P_TEACHER,
            keys.OBSERVATION,
            ("next", "reward"),
            ("next", "done"),
            ("next", "terminated"),
            ("next", "truncated"),
            ("next", "penalty"),
            ("next", "out_of_bounds"),
            keys.LABEL,
            keys.RECORD_AGGREGATED,
        ):
            assert key in steps.keys(True, True), key
        episode = steps.get(keys.RECORD_EPISODE).flatten()
        assert torch.bincount(episode).tolist() == [HORIZON * NUM_ENVS] * 3
        version = steps.get(keys.RECORD_LEARNER_VERSION).flatten()
        assert torch.equal(version, episode - 1)
        for e in range(3):
            env = steps.get(keys.RECORD_ENV).flatten()[episode == e]
            step = steps.get(keys.RECORD_STEP).flatten()[episode == e]
            pairs = sorted(zip(env.tolist(), step.tolist(), strict=True))
            assert pairs == [(i, s) for i in range(NUM_ENVS) for s in range(HORIZON)]

    def test_labels_are_the_aggregated_rows(self, full):
        _, t = full
        steps = load_record(Path(t.config.checkpoint_dir)).steps()
        kept = steps.get(keys.RECORD_AGGREGATED).flatten()
        aggregated = t.dataset.all()
        assert int(kept.sum()) == len(aggregated)
        assert torch.equal(steps.get(keys.LABEL)[kept], aggregated.get(keys.LABEL))
        assert torch.equal(steps.get(keys.OBSERVATION)[kept], aggregated.get(keys.OBSERVATION))

    def test_episode_zero_is_the_teachers(self, full):
        steps = load_record(full[0]).steps()
        first = steps.get(keys.RECORD_EPISODE).flatten() == 0
        assert (steps.get(keys.MIX_SOURCE)[first] == keys.SOURCE_TEACHER).all()
        assert steps.get(keys.TEACHER_QUERIED)[first].all()


class TestTrajectories:
    def test_trajectories_cover_every_row_once_in_step_order(self, full):
        record = load_record(full[0])
        seen = []
        for traj in record.trajectories():
            step = traj.get(keys.RECORD_STEP).flatten()
            assert torch.equal(step, torch.arange(int(step[0]), int(step[0]) + len(traj)))
            assert traj.get(keys.RECORD_ENV).unique().numel() == 1
            assert not traj.get(("next", "done"))[:-1].any()
            obs, nxt = traj.get(keys.OBSERVATION), traj.get(("next", keys.OBSERVATION))
            assert torch.equal(nxt[:-1], obs[1:]) and nxt[-1].abs().sum() > 0
            seen += step.tolist()
        assert len(seen) == len(record)

    @pytest.mark.parametrize("done_at", [[0], [2, 3], [5]])
    def test_split_after_done(self, tmp_path, done_at):
        from tensordict import TensorDict

        obs = torch.arange(12.0).reshape(2, 6, 1)
        done = torch.zeros(2, 6, 1, dtype=torch.bool)
        done[1, done_at] = True
        batch = TensorDict(
            {"observation": obs, ("next", "observation"): obs + 100, ("next", "done"): done},
            [2, 6],
        )
        writer = EpisodeRecord(tmp_path, capacity=4)  # grows
        writer.append(batch[:, :3], episode=0)
        writer.append(batch[:, 3:], episode=0)
        writer.commit(0)
        lengths = [len(t) for t in load_record(tmp_path).trajectories()]
        cuts = [d + 1 for d in done_at if d < 5] + [6]
        expected = [6] + [b - a for a, b in zip([0] + cuts[:-1], cuts, strict=True)]
        assert lengths == expected
        last = list(load_record(tmp_path).trajectories())[-1]
        assert last.get(("next", "observation"))[-1].item() == 111.0


KILLED = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from pathlib import Path
    import test_record
    from torchrl_upms.record.episodes import EpisodeRecord
    append = EpisodeRecord.append
    def stop_mid_episode(self, batch, episode):
        n = append(self, batch, episode)
        if episode == 2 and self._step == 8:  # half of episode 2 written: wait for the kill
            print("MID", flush=True)
            import time; time.sleep(600)
        return n
    EpisodeRecord.append = stop_mid_episode
    test_record.run(Path({ckpt!r}), 3)
    """
)


class TestResume:
    def test_resumed_run_records_what_the_uninterrupted_run_does(self, full, tmp_path):
        ckpt = tmp_path / "ck"
        run(ckpt, 2)
        run(ckpt, 3, resume=True)
        assert_same_record(ckpt, full[0])

    @pytest.mark.e2e
    def test_kill_9_mid_episode_then_resume(self, full, tmp_path):
        ckpt = tmp_path / "ck"
        code = KILLED.format(tests=str(Path(__file__).parent), ckpt=str(ckpt))
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        try:
            lines = iter(proc.stdout.readline, "")
            assert any(line.strip() == "MID" for line in lines)  # torchrl logs there too
        finally:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=60)
        meta = json.loads((ckpt / "record" / "meta.json").read_text())
        assert meta["rows"] == 2 * HORIZON * NUM_ENVS and meta["episode"] == 1
        written = load_record(ckpt)._rows  # the killed run wrote past the committed rows
        start = meta["rows"]
        assert written.get(keys.RECORD_EPISODE)[start : start + 8].eq(2).all()
        run(ckpt, 3, resume=True)
        assert_same_record(ckpt, full[0])


class TestSwitch:
    def test_no_record_flag(self):
        import argparse

        parser = argparse.ArgumentParser()
        add_flags(parser, TrainerConfig)
        assert from_flags(TrainerConfig, parser.parse_args([])).record is True
        assert from_flags(TrainerConfig, parser.parse_args(["--no-record"])).record is False

    @pytest.mark.parametrize("record", [True, False])
    def test_record_only_when_asked(self, tmp_path, record):
        t = run(tmp_path / "ck", 1, record=record)
        assert (tmp_path / "ck" / "record" / "meta.json").exists() == record
        assert (t.record is not None) == record

    def test_a_bad_value_is_named(self):
        with pytest.raises(TypeError, match="TrainerConfig.record"):
            TrainerConfig(record="yes")


class TestBadRecord:
    @pytest.fixture
    def copy(self, full, tmp_path):
        import shutil

        shutil.copytree(full[0] / "record", tmp_path / "record")
        return tmp_path

    @pytest.mark.parametrize("how", ["truncate", "delete"])
    def test_a_damaged_rows_file_is_named(self, copy, how):
        target = copy / "record" / "rows" / "observation.memmap"
        if how == "truncate":
            os.truncate(target, target.stat().st_size // 2)
        else:
            target.unlink()
        error = ValueError if how == "truncate" else FileNotFoundError
        with pytest.raises(error, match="observation.memmap"):
            load_record(copy)

    def test_missing_meta_is_named(self, copy):
        (copy / "record" / "meta.json").unlink()
        with pytest.raises(FileNotFoundError, match="meta.json"):
            load_record(copy)

    def test_bad_capacity(self, tmp_path):
        with pytest.raises(ValueError, match="capacity"):
            EpisodeRecord(tmp_path, capacity=0)
