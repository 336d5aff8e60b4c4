"""Exports of real runs' records read back by the field's readers: torchrl's
LeRobotExperienceReplay (a local hub snapshot, offline; once with the network cut) and HF
datasets for LeRobot v3.0, minari and torchrl's MinariExperienceReplay for Minari."""

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from torchrl_upms import keys
from torchrl_upms.data import export, load_record
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.trainers.trainer import InteractiveTrainer

pytest.importorskip("pyarrow")  # the data extra (CI installs it)


def run(ckpt: Path, obs: str, episodes: int = 2, horizon: int = 16) -> Path:
    torch.manual_seed(0)
    if obs == "pendulum":  # gymnasium's Pendulum-v1, the Pendulum recipe's teacher and net
        env = make_pendulum_env(num_envs=2)
        env.set_seed(0)
        teacher = make_pendulum_teacher(sticky=True)
        learner = make_state_learner(3, action_dim=1, hidden=(32, 32))
    else:
        env = make_env("lane", "udem1", num_envs=2, obs=obs, seed=0)
        teacher = make_teacher("lane", "udem1")
        learner = make_state_learner(7) if obs == "state" else make_camera_learner()
    t = InteractiveTrainer(
        env,
        teacher,
        learner,
        "upms",
        episodes=episodes,
        horizon=horizon,
        epochs=1,
        log_dir=str(ckpt.parent / "logs"),
        checkpoint_dir=str(ckpt),
        progress=False,
    )
    try:
        t.train()
    finally:
        t.close()
    return ckpt


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return {
        "state": run(root / "state", "state"),
        "camera": run(root / "cam", "camera", 2, 8),
        "pendulum": run(root / "pendulum", "pendulum", 2, 40),
    }


def ordered_steps(ckpt: Path):
    record = load_record(ckpt)
    return record, record.steps()[torch.cat(record.trajectory_indices())]


def as_snapshot(export_dir: Path, hub: Path, name: str) -> str:
    """``export_dir`` placed as the hub snapshot of ``local/<name>`` in the cache ``hub``."""
    repo = hub / f"datasets--local--{name}"
    (repo / "snapshots").mkdir(parents=True)
    (repo / "refs").mkdir()
    shutil.copytree(export_dir, repo / "snapshots" / "r0")
    (repo / "refs" / "main").write_text("r0")
    return f"local/{name}"


def decode(path: str) -> np.ndarray:
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(path)
    meta = reader.__next__()
    width, height = meta["size"]
    return np.stack([np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader])


def offline_hub(monkeypatch, hub: Path) -> None:
    """HF_HUB_OFFLINE=1 and HF_HUB_CACHE=hub (the hub reads both when imported: its
    constants are set too)."""
    import huggingface_hub.constants as constants

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(hub))
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(hub))
    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)


LEROBOT_READ = textwrap.dedent(
    """
    import sys, torch
    from torchrl.data.datasets import LeRobotExperienceReplay
    rb = LeRobotExperienceReplay({repo!r}, root={root!r}, download=True, decode_video=False)
    data = rb.storage[torch.arange(len(rb))]
    torch.save({{"action": data["action"], "intervention": data["intervention"],
                "n": len(rb)}}, {out!r})
    """
)


class TestLeRobot:
    @pytest.mark.parametrize("obs", ["state", "camera", "pendulum"])
    def test_torchrl_reads_back_every_frame(self, runs, tmp_path, monkeypatch, obs):
        from torchrl.data.datasets import LeRobotExperienceReplay

        record, steps = ordered_steps(runs[obs])
        export(runs[obs], tmp_path / "lr")
        offline_hub(monkeypatch, tmp_path / "hub")
        repo = as_snapshot(tmp_path / "lr", tmp_path / "hub", obs)
        rb = LeRobotExperienceReplay(repo, root=tmp_path / "conv", decode_video=False)
        data = rb.storage[torch.arange(len(rb))]
        assert len(rb) == len(record) == len(steps)
        action = steps.get(keys.ACTION)  # LeRobot keeps a shape (1,) feature scalar
        assert torch.equal(data["action"].reshape(action.shape), action)
        teacher = steps.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER
        assert torch.equal(data["intervention"].reshape(-1), teacher)
        assert torch.equal(data["complementary_info", "is_intervention"].reshape(-1), teacher)
        label = steps.get(keys.LABEL)
        assert torch.equal(data["complementary_info", "label"].reshape(label.shape), label)
        assert torch.equal(data["next", "reward"], steps.get(("next", "reward")))
        lengths = [len(i) for i in record.trajectory_indices()]
        assert torch.bincount(data["episode"]).tolist() == lengths
        if obs != "camera":
            assert torch.equal(data["observation", "state"], steps.get(keys.OBSERVATION))
        else:
            ref = data["observation", "image", "pixels"]
            (source,) = ref.sources
            frames = torch.from_numpy(decode(source))
            assert torch.equal(ref.frame_index, torch.arange(len(rb)))
            error = (frames.float() - steps.get(keys.PIXELS).float()).abs()
            assert frames.shape == steps.get(keys.PIXELS).shape
            psnr = 10 * torch.log10(255**2 / error.square().mean())
            assert error.mean() < 5.0 and psnr > 30  # H.264 with 4:2:0 chroma

    @pytest.mark.parametrize("obs", ["state", "pendulum"])
    def test_hf_datasets_reads_the_parquet(self, runs, tmp_path, obs):
        from datasets import load_dataset

        record, steps = ordered_steps(runs[obs])
        export(runs[obs], tmp_path / "lr")
        files = sorted(str(p) for p in (tmp_path / "lr" / "data").rglob("*.parquet"))
        dataset = load_dataset("parquet", data_files=files, split="train").with_format("torch")
        assert len(dataset) == len(record)
        frames = dataset[:]  # every column, as tensors (LeRobot keeps shape (1,) scalar)
        action = steps.get(keys.ACTION)
        assert torch.equal(frames["action"].reshape(action.shape), action)
        assert torch.equal(frames["intervention"], steps.get(keys.MIX_SOURCE).reshape(-1) == 0)
        assert torch.equal(frames["complementary_info.source"], steps.get(keys.MIX_SOURCE)[:, 0])

    def test_layout_and_sidecar(self, runs, tmp_path):
        import json

        export(runs["camera"], tmp_path / "lr")
        out = tmp_path / "lr"
        for path in (
            "meta/info.json",
            "meta/stats.json",
            "meta/tasks.parquet",
            "meta/iil.json",
            "meta/episodes/chunk-000/file-000.parquet",
            "data/chunk-000/file-000.parquet",
            "videos/observation.images.pixels/chunk-000/file-000.mp4",
        ):
            assert (out / path).is_file(), path
        info = json.loads((out / "meta/info.json").read_text())
        assert info["codebase_version"] == "v3.0" and info["features"]["intervention"] == {
            "dtype": "bool",
            "shape": [1],
            "names": None,
        }
        sidecar = json.loads((out / "meta/iil.json").read_text())
        assert len(sidecar["episodes"]) == info["total_episodes"]
        assert sidecar["run"]["algorithm"] == "upms"

    @pytest.mark.e2e
    def test_offline_with_the_network_cut(self, runs, tmp_path, network_cut):
        record, steps = ordered_steps(runs["state"])
        export(runs["state"], tmp_path / "lr")
        repo = as_snapshot(tmp_path / "lr", tmp_path / "hub", "cut")
        code = LEROBOT_READ.format(
            repo=repo, root=str(tmp_path / "conv"), out=str(tmp_path / "read.pt")
        )
        env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HUB_CACHE": str(tmp_path / "hub")}
        subprocess.run([*network_cut, sys.executable, "-c", code], check=True, env=env, timeout=300)
        read = torch.load(tmp_path / "read.pt")
        assert read["n"] == len(record) and torch.equal(read["action"], steps.get(keys.ACTION))


class TestMinari:
    @pytest.mark.parametrize("obs", ["state", "camera", "pendulum"])
    def test_minari_reads_back_every_step(self, runs, tmp_path, monkeypatch, obs):
        import minari
        from torchrl.data.datasets import MinariExperienceReplay

        record, steps = ordered_steps(runs[obs])
        export(runs[obs], tmp_path / "mn", format="minari", dataset_id=f"test/lane/{obs}-v0")
        monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "mn"))
        dataset = minari.load_dataset(f"test/lane/{obs}-v0")
        assert dataset.total_steps == len(record)
        episodes = list(dataset.iterate_episodes())
        actions = np.concatenate([e.actions for e in episodes])
        assert np.array_equal(actions, steps.get(keys.ACTION).numpy())
        key = keys.PIXELS if obs == "camera" else keys.OBSERVATION
        first = np.concatenate([e.observations[:-1] for e in episodes])
        assert np.array_equal(first, steps.get(key).numpy())  # exact, images included
        intervention = np.concatenate([e.infos["intervention"][1:] for e in episodes])
        teacher = steps.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER
        assert np.array_equal(intervention, teacher.numpy())  # info t + 1: step t's
        rb = MinariExperienceReplay(
            f"test/lane/{obs}-v0",
            batch_size=4,
            load_from_local_minari=True,
            root=str(tmp_path / "conv"),
        )
        data = rb.storage[torch.arange(len(rb))]
        assert len(rb) == len(record)
        assert data["action"].shape == steps.get(keys.ACTION).shape
        assert data["next", "info", "intervention"].shape == (len(record),)

    @pytest.mark.xfail(
        strict=True,
        reason="torchrl 0.14.1's MinariExperienceReplay stores its converted copy with "
        "memmap_like (no content): every value reads back as zero",
    )
    def test_torchrl_reads_the_values(self, runs, tmp_path, monkeypatch):
        from torchrl.data.datasets import MinariExperienceReplay

        _, steps = ordered_steps(runs["state"])
        export(runs["state"], tmp_path / "mn", format="minari", dataset_id="test/lane/v-v0")
        monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "mn"))
        rb = MinariExperienceReplay(
            "test/lane/v-v0",
            batch_size=4,
            load_from_local_minari=True,
            root=str(tmp_path / "conv"),
        )
        data = rb.storage[torch.arange(len(rb))]
        assert torch.equal(data["action"], steps.get(keys.ACTION))
        teacher = steps.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER
        assert torch.equal(data["next", "info", "intervention"].reshape(-1), teacher)


KILLED_EXPORT = textwrap.dedent(
    """
    from torchrl_upms.data import export
    export({run!r}, {out!r}, overwrite=True)
    """
)


class TestBadInput:
    def test_unknown_format(self, runs, tmp_path):
        with pytest.raises(ValueError, match="'parquet'.*lerobot"):
            export(runs["state"], tmp_path / "out", format="parquet")

    def test_non_empty_target(self, runs, tmp_path):
        (tmp_path / "out").mkdir()
        (tmp_path / "out" / "mine.txt").write_text("keep")
        with pytest.raises(FileExistsError, match="overwrite=True"):
            export(runs["state"], tmp_path / "out")
        assert (tmp_path / "out" / "mine.txt").read_text() == "keep"
        with pytest.raises(FileExistsError, match="not an export"):  # not a previous export
            export(runs["state"], tmp_path / "out", overwrite=True)
        assert (tmp_path / "out" / "mine.txt").read_text() == "keep"
        export(runs["state"], tmp_path / "lr")
        (tmp_path / "lr" / "mine.txt").write_text("stale")
        export(runs["state"], tmp_path / "lr", overwrite=True)  # a previous export: replaced
        assert not (tmp_path / "lr" / "mine.txt").exists()

    @pytest.mark.parametrize("how", ["truncate", "missing-file", "missing-record"])
    def test_a_damaged_record_names_the_file(self, runs, tmp_path, how):
        shutil.copytree(runs["state"], tmp_path / "run")
        target = tmp_path / "run" / "record" / "rows" / "action.memmap"
        if how == "truncate":
            os.truncate(target, 10)
        elif how == "missing-file":
            target.unlink()
        else:
            shutil.rmtree(tmp_path / "run" / "record")
        error = ValueError if how == "truncate" else FileNotFoundError
        name = "meta.json" if how == "missing-record" else "action.memmap"
        with pytest.raises(error, match=name):
            export(tmp_path / "run", tmp_path / "out")
        assert not (tmp_path / "out").exists() and not (tmp_path / ".out.partial").exists()

    @pytest.mark.e2e
    @pytest.mark.parametrize("existing", [False, True])
    def test_kill_9_during_export(self, runs, tmp_path, existing):
        out = tmp_path / "out"
        if existing:
            export(runs["camera"], out, format="minari")
        before = sorted(p.relative_to(out) for p in out.rglob("*")) if existing else None
        code = KILLED_EXPORT.format(run=str(runs["camera"]), out=str(out))
        proc = subprocess.Popen([sys.executable, "-c", code])
        partial = tmp_path / ".out.partial"
        deadline = time.monotonic() + 120
        while not partial.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
        assert proc.returncode == -signal.SIGKILL  # killed before it finished
        if existing:
            assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
        else:
            assert not out.exists()
        export(runs["camera"], out, overwrite=True)  # the next export cleans up
        assert (out / "meta" / "info.json").exists() and not partial.exists()
