"""Checkpoints that cannot be read wrong: real files corrupted, a real full disk (tmpfs), a
real kill -9 during the save; every resume compared with the uninterrupted run."""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.checkpoint import (
    MANIFEST,
    CorruptCheckpointError,
    checkpoint_to_resume,
    write_checkpoint,
)
from torchrl_upms.trainers.trainer import InteractiveTrainer

COUNTS = ("episode", "interventions", "teacher_steps", "learner_steps", "rows_added", "loss")


def trainer(ckpt: Path, episodes: int, obs: str = "state") -> InteractiveTrainer:
    torch.manual_seed(0)
    env = make_env("lane", "udem1", num_envs=2, obs=obs, seed=0)
    if obs == "camera":
        from torchrl_upms.modules.models import make_camera_learner

        learner = make_camera_learner()
    else:
        learner = make_state_learner(7)
    return InteractiveTrainer(
        env,
        make_teacher("lane", "udem1"),
        learner,
        "upms-ne",
        episodes=episodes,
        horizon=16,
        epochs=1,
        log_dir=str(ckpt.parent / "logs"),
        checkpoint_dir=str(ckpt),
        progress=False,
    )


def run(ckpt: Path, episodes: int, resume: bool = False, obs: str = "state") -> list[dict]:
    t = trainer(ckpt, episodes, obs)
    try:
        return t.train(resume=resume)
    finally:
        t.close()


def counts(rows):
    return [{k: r[k] for k in COUNTS} for r in rows]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    return counts(run(tmp_path_factory.mktemp("full") / "ck", 3))


WRITE_TWO_EPISODES = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {tests!r})
    from pathlib import Path
    from test_checkpoint_integrity import run
    run(Path({ckpt!r}), 2)
    """
)


@pytest.fixture(scope="module")
def two_episodes(tmp_path_factory) -> Path:
    """A run's checkpoints after 2 episodes, written by another process (as a real run's are:
    this process never maps their files, so damaging them is safe)."""
    ckpt = tmp_path_factory.mktemp("two") / "ck"
    code = WRITE_TWO_EPISODES.format(tests=str(Path(__file__).parent), ckpt=str(ckpt))
    subprocess.run([sys.executable, "-c", code], check=True, timeout=600)
    return ckpt


def copy_of(two_episodes: Path, tmp_path: Path) -> Path:
    ckpt = tmp_path / "ck"
    shutil.copytree(two_episodes, ckpt)
    return ckpt


def damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif how == "zero":
        path.write_bytes(bytes(len(data)))
    elif how == "garble":
        path.write_bytes(data[:8] + bytes(b ^ 0xFF for b in data[8:40]) + data[40:])
    elif how == "delete":
        path.unlink()


def file_kinds(checkpoint: Path) -> dict[str, Path]:
    """One file of each kind in a real checkpoint: the state, the dataset's meta, its memmap
    rows and its JSON metadata."""
    files = [p for p in checkpoint.rglob("*") if p.is_file() and p.name != MANIFEST]
    kinds = {"state.pt": checkpoint / "state.pt", "meta.pt": checkpoint / "dataset" / "meta.pt"}
    kinds["memmap"] = next(p for p in files if p.suffix == ".memmap")
    kinds["json"] = next(p for p in files if p.suffix == ".json")
    return kinds


class TestCorruptFiles:
    @pytest.mark.parametrize("kind", ["state.pt", "meta.pt", "memmap", "json"])
    @pytest.mark.parametrize("how", ["truncate", "zero", "garble", "delete"])
    def test_falls_back_to_the_previous_checkpoint(
        self, tmp_path, two_episodes, uninterrupted, kind, how
    ):
        ckpt = copy_of(two_episodes, tmp_path)  # checkpoint: after episode 1; .old: after 0
        target = file_kinds(ckpt / "checkpoint")[kind]
        damage(target, how)
        with pytest.warns(UserWarning, match=str(target.name)):
            rows = run(ckpt, 3, resume=True)
        assert counts(rows) == uninterrupted  # episode 1 rerun from episode 0's state

    def test_none_intact_names_every_damaged_file(self, tmp_path, two_episodes):
        ckpt = copy_of(two_episodes, tmp_path)
        damage(ckpt / "checkpoint" / "state.pt", "truncate")
        damage(ckpt / "checkpoint.old" / "dataset" / "meta.pt", "zero")
        pattern = r"checkpoint/state\.pt.*checkpoint\.old/dataset/meta\.pt"
        with pytest.raises(CorruptCheckpointError, match=pattern):
            run(ckpt, 3, resume=True)

    def test_a_complete_tmp_wins_over_old(self, tmp_path):
        path = tmp_path / "c"
        write_checkpoint(path, {"episode": 0})
        write_checkpoint(path, {"episode": 1})  # c (1), c.old (0)
        os.replace(path, path.with_name("c.tmp"))  # a crash between the renames
        assert checkpoint_to_resume(path) == path.with_name("c.tmp")

    def test_an_unfinished_tmp_is_ignored_quietly(self, tmp_path, recwarn):
        path = tmp_path / "c"
        write_checkpoint(path, {"episode": 0})
        tmp = path.with_name("c.tmp")
        tmp.mkdir()
        (tmp / "state.pt").write_bytes(b"half")
        assert checkpoint_to_resume(path) == path and not recwarn.list

    def test_manifest_lists_sizes_and_checksums(self, tmp_path):
        path = write_checkpoint(tmp_path / "c", {"x": torch.ones(3)})
        manifest = json.loads((path / MANIFEST).read_text())["files"]
        assert set(manifest) == {"state.pt"}
        assert manifest["state.pt"]["size"] == (path / "state.pt").stat().st_size


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=6000k", "tmpfs", str(mount)], capture_output=True
    )
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


class TestFullDisk:
    def test_enospc_with_the_path_and_no_partial_files(self, small_disk, tmp_path):
        ckpt = small_disk / "ck"
        t = trainer(ckpt, 3, obs="camera")  # ~3 MB a checkpoint: the 2nd does not fit
        try:
            with pytest.raises(OSError) as err:
                t.train()
        finally:
            t.close()
        assert err.value.errno == errno.ENOSPC and "checkpoint.tmp" in str(err.value)
        assert not (ckpt / "checkpoint.tmp").exists()  # nothing partial left
        saved = checkpoint_to_resume(ckpt / "checkpoint")  # the previous one is intact
        assert saved is not None and (saved / MANIFEST).exists()


KILLED_RUN = textwrap.dedent(
    """
    import sys, torch
    sys.path.insert(0, {tests!r})
    from test_checkpoint_integrity import run
    from pathlib import Path
    run(Path({ckpt!r}), 3, obs="camera")
    """
)


@pytest.mark.e2e
@pytest.mark.slow
class TestKillDuringSave:
    @pytest.mark.parametrize("delay", [0.0, 0.02, 0.08])
    def test_kill_9_while_writing_then_resume(self, tmp_path, delay):
        """kill -9 as soon as (then a little after) the second checkpoint's .tmp appears: the
        save is cut in the dump, the torch.save or the manifest; the resume is exact."""
        ckpt = tmp_path / "ck"
        code = KILLED_RUN.format(tests=str(Path(__file__).parent), ckpt=str(ckpt))
        proc = subprocess.Popen([sys.executable, "-c", code])
        final, tmp = ckpt / "checkpoint", ckpt / "checkpoint.tmp"
        deadline = time.time() + 300
        while not (final.exists() and tmp.exists()) and proc.poll() is None:
            assert time.time() < deadline
            time.sleep(0.001)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        rows = run(ckpt, 3, resume=True, obs="camera")
        full = run(tmp_path / "full" / "ck", 3, obs="camera")
        assert counts(rows) == counts(full)


def test_a_checkpoint_from_before_manifests_still_resumes(tmp_path):
    path = write_checkpoint(tmp_path / "c", {"episode": 4})
    (path / MANIFEST).unlink()  # as an older version wrote it
    with pytest.warns(UserWarning, match="older version"):
        assert checkpoint_to_resume(path) == path
