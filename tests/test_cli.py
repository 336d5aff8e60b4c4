"""A learner you can load (config.json, learner.pt, load_learner) and the one command
(``torchrl-upms train | teach | eval | inspect | export``), run as a user runs them."""

import csv
import importlib.util
import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_upms import keys
from torchrl_upms.cli.main import main
from torchrl_upms.collectors.evaluation import ActWith
from torchrl_upms.config import TrainerConfig
from torchrl_upms.contracts import draw_start_poses, find_start_pose_env
from torchrl_upms.data import load_record
from torchrl_upms.data.learner_io import load_learner
from torchrl_upms.data.recipes import build, recipe
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.modules.models import make_camera_learner
from torchrl_upms.record.trajectory_plot import plot_trajectory
from torchrl_upms.record.trajectory_video import trajectory_frames
from torchrl_upms.trainers.run_files import (
    read_run_config,
    run_config,
    save_learner,
    write_run_config,
)
from torchrl_upms.trainers.trainer import InteractiveTrainer

ROOT = Path(__file__).resolve().parents[1]
LEARNERS = {
    "state": recipe("torchrl_upms.modules.models.make_state_learner", obs_dim=STATE_DIM),
    "camera": recipe("torchrl_upms.modules.models.make_camera_learner", mc="full"),
}


def finished_run(tmp_path, obs):
    """A trained lane run saved as the recipes save it: (trainer, eval env, run folder)."""
    torch.manual_seed(0)
    env = make_env("lane", "loop_empty", num_envs=1, obs=obs, seed=0)
    eval_env = make_env("lane", "loop_empty", num_envs=2, obs=obs, seed=1)
    config = TrainerConfig(episodes=2, horizon=8, epochs=1, log_dir=str(tmp_path), progress=False)
    learner = build(LEARNERS[obs], [LEARNERS[obs]["factory"]])
    trainer = InteractiveTrainer(env, make_teacher("lane", "loop_empty"), learner, "upms", config)
    trainer.train()
    trainer.close()
    run_dir = tmp_path / "run"
    settings = run_config(algorithm=trainer.algorithm, config=config, learner=LEARNERS[obs])
    write_run_config(run_dir, settings)
    save_learner(run_dir, trainer.learner)
    return trainer, eval_env, run_dir


def command(*args, cwd, check=True):
    """``torchrl-upms ARGS`` in a fresh process (this checkout's package)."""
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    done = subprocess.run(
        [sys.executable, "-m", "torchrl_upms.cli.main", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if check:
        assert done.returncode == 0, done.stderr[-4000:]
    return done


def last_json(done):
    """The JSON line ``--json`` prints last (torchrl may log before it)."""
    return json.loads(done.stdout.splitlines()[-1])


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


class TestLoadLearner:
    @pytest.mark.parametrize("obs", ["state", "camera"])
    def test_actions_bit_equal_on_the_evaluation_starts(self, tmp_path, obs):
        trainer, eval_env, run_dir = finished_run(tmp_path, obs)
        loaded = load_learner(run_dir)
        assert not loaded.training
        trained = trainer.learner.eval()
        rollouts = []
        for learner in (trained, loaded):
            poses = draw_start_poses(eval_env, trainer.config.eval_seed)  # the held-out starts
            find_start_pose_env(eval_env).set_start_poses(poses)
            with torch.no_grad():
                act = ActWith(learner, keys.LEARNER_ACTION)
                rollouts.append(eval_env.rollout(8, act, break_when_any_done=False))
        assert torch.equal(rollouts[0][keys.ACTION], rollouts[1][keys.ACTION])
        assert torch.equal(rollouts[0]["next", "reward"], rollouts[1]["next", "reward"])
        with torch.no_grad():  # the loaded learner on the trained one's steps, one at a time
            for t in range(rollouts[0].shape[-1]):  # (a batch of another size rounds otherwise)
                step = rollouts[0][:, t]
                again = loaded(step.exclude(keys.LEARNER_ACTION, keys.ACTION).clone())
                assert torch.equal(again[keys.LEARNER_ACTION], step[keys.ACTION])

    @pytest.mark.parametrize("missing", ["config.json", "learner.pt"])
    def test_a_missing_file_is_named(self, tmp_path, missing):
        _, _, run_dir = finished_run(tmp_path, "state")
        (run_dir / missing).unlink()
        with pytest.raises(FileNotFoundError, match=missing):
            load_learner(run_dir)

    @pytest.mark.parametrize("factory", ["os.system", "torchrl_upms.config.TrainerConfig"])
    def test_an_unknown_factory_is_refused(self, tmp_path, factory):
        _, _, run_dir = finished_run(tmp_path, "state")
        settings = read_run_config(run_dir)
        settings["learner"] = {"factory": factory, "kwargs": {}}
        write_run_config(run_dir, settings)
        with pytest.raises(ValueError, match=f"Unknown factory '{factory}'"):
            load_learner(run_dir)

    def test_a_factory_of_your_own(self, tmp_path):
        trainer, _, run_dir = finished_run(tmp_path, "state")
        settings = read_run_config(run_dir)
        settings["learner"] = {"factory": "mine.make", "kwargs": {"obs_dim": STATE_DIM}}
        write_run_config(run_dir, settings)
        from torchrl_upms.modules.models import make_state_learner

        loaded = load_learner(run_dir, factories={"mine.make": make_state_learner})
        for a, b in zip(loaded.parameters(), trainer.learner.parameters(), strict=True):
            assert torch.equal(a, b)

    def test_weights_are_loaded_without_unpickling_objects(self, tmp_path):
        _, _, run_dir = finished_run(tmp_path, "state")
        torch.save({"weights": TrainerConfig()}, run_dir / "learner.pt")  # not only tensors
        with pytest.raises(pickle.UnpicklingError):
            load_learner(run_dir)


LANE = ["--obs", "state", "--episodes", "2", "--horizon", "16", "--eval-envs", "2"]
LANE += ["--epochs", "1", "--threads", "1", "--algorithm", "upms"]


@pytest.fixture(scope="module")
def lane_run(tmp_path_factory):
    """``torchrl-upms train lane`` (short, state), and the same flags through the example."""
    tmp = tmp_path_factory.mktemp("cmd")
    command("train", "lane", *LANE, "--out", str(tmp / "cmd"), cwd=tmp)
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "lane_following.py"), *LANE, "--out", "ex"],
        cwd=tmp,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    return tmp


class TestCommand:
    def test_train_gives_the_example_s_counts_byte_for_byte(self, lane_run):
        ours, example = lane_run / "cmd" / "metrics.csv", lane_run / "ex" / "metrics.csv"
        assert ours.read_bytes() == example.read_bytes()

    def test_the_run_folder(self, lane_run):
        run_dir = lane_run / "cmd" / "checkpoints" / "upms-seed0"
        settings = read_run_config(run_dir)
        assert settings["algorithm"]["name"] == "upms"
        assert settings["trainer"]["horizon"] == 16 and settings["backend"]["backend"] == "direct"
        assert settings["env"]["kwargs"]["obs"] == "state"
        assert set(settings["versions"]) == {
            "python",
            "torch",
            "torchrl",
            "tensordict",
            "torchrl_upms",
        }
        assert rows_of(run_dir / "metrics.csv") == rows_of(lane_run / "cmd" / "metrics.csv")
        assert (run_dir / "learner.pt").is_file() and (run_dir / "checkpoint").is_dir()

    @pytest.mark.e2e
    def test_eval_reproduces_the_run_s_last_evaluation(self, lane_run):
        run_dir = lane_run / "cmd" / "checkpoints" / "upms-seed0"
        scores = last_json(command("eval", "--run", str(run_dir), "--json", cwd=lane_run))
        last = rows_of(run_dir / "metrics.csv")[-1]
        assert scores and {name: float(last[name]) for name in scores} == scores

    def test_eval_on_another_env_recipe(self, lane_run, monkeypatch, capsys):
        run_dir = lane_run / "cmd" / "checkpoints" / "upms-seed0"
        flags = ["--map", "loop_empty", "--num-envs", "3", "--horizon", "4", "--json"]
        monkeypatch.chdir(lane_run)  # in this process (a fresh one: the test above)
        main(["eval", "--run", str(run_dir), *flags])
        scores = json.loads(capsys.readouterr().out.splitlines()[-1])
        last = rows_of(run_dir / "metrics.csv")[-1]
        assert scores["eval_laps"] != float(last["eval_laps"])

    def test_inspect_tells_who_drove(self, lane_run, monkeypatch, capsys):
        run_dir = lane_run / "cmd" / "checkpoints" / "upms-seed0"
        monkeypatch.chdir(lane_run)
        main(["inspect", "--run", str(run_dir)])
        out = capsys.readouterr().out
        rows = rows_of(run_dir / "metrics.csv")
        assert "| episode | steps | teacher | learner | explorer | interventions |" in out
        teacher = sum(int(r["teacher_steps"]) for r in rows)
        assert f"| total | {2 * 16} | {teacher} |" in out  # 2 episodes x 1 robot x 16 steps

    @pytest.mark.parametrize("sub", ["eval", "inspect"])
    @pytest.mark.parametrize("missing", ["config.json", "learner.pt", "metrics.csv"])
    def test_a_folder_that_is_no_finished_run_exits_2_naming_the_file(
        self, lane_run, tmp_path, monkeypatch, capsys, sub, missing
    ):
        source = lane_run / "cmd" / "checkpoints" / "upms-seed0"
        for name in ("config.json", "learner.pt", "metrics.csv"):
            if name != missing:
                (tmp_path / name).write_bytes((source / name).read_bytes())
        reads = {"eval": ("config.json", "learner.pt"), "inspect": ("config.json", "metrics.csv")}
        monkeypatch.chdir(tmp_path)
        if missing in reads[sub]:  # in this process (a fresh one: test_a_fresh_process_exits_2)
            assert f"No {missing} in {tmp_path}" in cli_error(capsys, sub, "--run", str(tmp_path))
        else:
            main([sub, "--run", str(tmp_path)])
            assert capsys.readouterr().out

    @pytest.mark.parametrize(
        "args",
        [
            [],
            ["train"],
            ["train", "lane"],
            ["train", "pendulum"],
            ["train", "car-racing"],
            ["teach"],
            ["eval"],
            ["inspect"],
            ["export"],
        ],
    )
    def test_help_shows_the_defaults(self, capsys, args):
        with pytest.raises(SystemExit) as exit_:
            main([*args, "--help"])
        out = capsys.readouterr().out
        assert exit_.value.code == 0 and "usage: torchrl-upms" in out
        if args in (["train", "lane"], ["teach"]):
            teacher = "human" if args == ["teach"] else "script"
            assert f"(default: {teacher})" in " ".join(out.split())

    @pytest.mark.parametrize(
        "args,message",
        [
            (["fly"], "invalid choice: 'fly'"),
            (["train", "boat"], "invalid choice: 'boat'"),
            (["train", "lane", "--seeds", "0"], "--seeds: must be >= 1, got 0"),
            (["eval", "--run", ".", "--horizon", "0"], "--horizon: must be >= 1, got 0"),
        ],
    )
    def test_bad_flags_exit_2(self, tmp_path, monkeypatch, capsys, args, message):
        monkeypatch.chdir(tmp_path)
        assert message in cli_error(capsys, *args)

    @pytest.mark.e2e
    @pytest.mark.parametrize(
        "args,message",
        [(["fly"], "invalid choice: 'fly'"), (["eval", "--run", "."], "No config.json in .")],
    )
    def test_a_fresh_process_exits_2(self, tmp_path, args, message):
        """The installed command's exit status and stderr (the tests above call main here)."""
        done = command(*args, cwd=tmp_path, check=False)
        assert done.returncode == 2 and message in done.stderr
        assert "Traceback" not in done.stderr


class TestPendulumRecipe:
    @pytest.mark.e2e
    def test_eval_reproduces_the_learner_s_score(self, tmp_path, monkeypatch, capsys):
        """In this process (the lane recipe's test runs the command in fresh ones)."""
        flags = ["--episodes", "2", "--horizon", "20", "--num-envs", "2", "--eval-envs", "2"]
        monkeypatch.chdir(tmp_path)
        main(["train", "pendulum", *flags, "--epochs", "1", "--out", "out"])
        run_dir = tmp_path / "out" / "checkpoints" / "upms-seed0"
        capsys.readouterr()
        main(["eval", "--run", str(run_dir), "--json"])
        scores = json.loads(capsys.readouterr().out.splitlines()[-1])
        assert scores["eval_return"] == float(rows_of(run_dir / "metrics.csv")[-1]["eval_return"])
        assert scores["eval_out_of_bounds"] is None  # Pendulum has no out_of_bounds


@pytest.mark.box2d
@pytest.mark.skipif(importlib.util.find_spec("Box2D") is None, reason="the box2d extra")
class TestCarRacingRecipe:
    @pytest.mark.e2e
    def test_eval_reproduces_the_learner_s_score(self, tmp_path):
        flags = ["--episodes", "2", "--horizon", "40", "--eval-episodes", "1", "--epochs", "1"]
        command("train", "car-racing", *flags, "--out", "out", cwd=tmp_path)
        run_dir = tmp_path / "out" / "checkpoints" / "upms-seed0"
        scores = last_json(command("eval", "--run", str(run_dir), "--json", cwd=tmp_path))
        last = rows_of(run_dir / "metrics.csv")[-1]
        assert scores["eval_return"] == float(last["eval_return"])
        assert scores["eval_out_of_bounds"] == float(last["eval_out_of_bounds"])


def cli_error(capsys, *args) -> str:
    """``torchrl-upms ARGS`` in this process, expected to exit 2: its stderr."""
    with pytest.raises(SystemExit) as exit_:
        main(list(args))
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert "Traceback" not in err
    return err


def recorded_run(lane_run) -> Path:
    return lane_run / "cmd" / "checkpoints" / "upms-seed0"


def damaged_copy(run_dir: Path, tmp_path: Path, damage: str) -> tuple[Path, str]:
    """A copy of the run's record with a rows file ``damage``d ("truncated" or "missing")."""
    copy = tmp_path / "damaged"
    shutil.copytree(run_dir / "record", copy / "record")
    victim = sorted((copy / "record" / "rows").rglob("*.memmap"))[0]
    if damage == "missing":
        victim.unlink()
        return copy, f"The record file {victim} is missing."
    victim.write_bytes(victim.read_bytes()[:-4])
    return copy, f"The record file {victim} is truncated or damaged"


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory):
    """A tiny lane run on the camera, with its episode record (pixels)."""
    ckpt = tmp_path_factory.mktemp("camera") / "ck"
    torch.manual_seed(0)
    env = make_env("lane", "loop_empty", num_envs=1, obs="camera", seed=0)
    trainer = InteractiveTrainer(
        env,
        make_teacher("lane", "loop_empty"),
        make_camera_learner(),
        "upms",
        episodes=2,
        horizon=4,
        epochs=1,
        log_dir=str(ckpt.parent / "logs"),
        checkpoint_dir=str(ckpt),
        progress=False,
    )
    try:
        trainer.train()
    finally:
        trainer.close()
    return ckpt


class TestExportCommand:
    def test_the_lerobot_export_reads_back(self, lane_run, tmp_path, capsys):
        pq = pytest.importorskip("pyarrow.parquet")
        run_dir, out = recorded_run(lane_run), tmp_path / "lr"
        flags = ["--format", "lerobot", "--fps", "10", "--task", "stay in lane"]
        main(["export", "--run", str(run_dir), "--out", str(out), *flags])
        record = load_record(run_dir)
        parts = record.trajectory_indices()
        info = json.loads((out / "meta" / "info.json").read_text())
        assert info["total_frames"] == len(record) == 2 * 16
        assert info["total_episodes"] == len(parts) and info["fps"] == 10.0
        assert pq.read_table(out / "meta" / "tasks.parquet").column("task").to_pylist() == [
            "stay in lane"
        ]
        data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
        actions = torch.tensor(data.column("action").to_pylist())
        assert torch.equal(actions, record.steps()[torch.cat(parts)].get(keys.ACTION))
        assert f"wrote {out} (lerobot): {len(record)} frames, {len(parts)} episodes" in (
            capsys.readouterr().out
        )

    def test_the_minari_export_reads_back(self, lane_run, tmp_path, monkeypatch, capsys):
        minari = pytest.importorskip("minari")
        run_dir, out = recorded_run(lane_run), tmp_path / "mn"
        main(
            [
                "export",
                "--run",
                str(run_dir),
                "--out",
                str(out),
                "--format",
                "minari",
                "--dataset-id",
                "test/lane/cli-v0",
            ]
        )
        assert "minari.load_dataset('test/lane/cli-v0')" in capsys.readouterr().out
        monkeypatch.setenv("MINARI_DATASETS_PATH", str(out))
        dataset = minari.load_dataset("test/lane/cli-v0")
        record = load_record(run_dir)
        assert dataset.total_steps == len(record)
        assert dataset.total_episodes == len(record.trajectory_indices())

    def test_a_non_empty_target_needs_overwrite(self, lane_run, tmp_path, capsys):
        pytest.importorskip("pyarrow")
        run_dir, out = recorded_run(lane_run), tmp_path / "lr"
        out.mkdir()
        (out / "keep.txt").write_text("mine")
        args = ["export", "--run", str(run_dir), "--out", str(out), "--format", "lerobot"]
        err = cli_error(capsys, *args)
        assert f"--out {out} is not empty; pass --overwrite to replace it" in err
        assert (out / "keep.txt").read_text() == "mine"  # left as it was
        err = cli_error(capsys, *args, "--overwrite")  # not a previous export: refused
        assert "is not an export (it has no .torchrl_upms_export.json)" in err
        assert [p.name for p in out.iterdir()] == ["keep.txt"]
        (out / "keep.txt").unlink()
        main(args)
        (out / "keep.txt").write_text("stale")
        main([*args, "--overwrite"])  # a previous export: replaced
        assert not (out / "keep.txt").exists() and (out / "meta" / "info.json").is_file()

    @pytest.mark.parametrize(
        "flags,message",
        [
            (["--format", "csv"], "argument --format: invalid choice: 'csv'"),
            ([], "the following arguments are required: --format"),
            (["--format", "lerobot", "--fps", "0"], "--fps: must be a finite number > 0, got 0.0"),
            (["--format", "lerobot", "--fps", "nan"], "--fps: must be a finite number > 0"),
            (
                ["--format", "lerobot", "--dataset-id", "a/b-v0"],
                "--dataset-id applies to --format minari only, not lerobot",
            ),
            (
                ["--format", "minari", "--task", "drive"],
                "--task applies to --format lerobot only, not minari",
            ),
        ],
    )
    def test_bad_flags_exit_2_naming_them(self, lane_run, tmp_path, capsys, flags, message):
        run_dir = recorded_run(lane_run)
        err = cli_error(
            capsys, "export", "--run", str(run_dir), "--out", str(tmp_path / "x"), *flags
        )
        assert message in err
        assert not (tmp_path / "x").exists()

    def test_a_target_that_is_a_file_exits_2(self, lane_run, tmp_path, capsys):
        (tmp_path / "x").write_text("")
        err = cli_error(
            capsys,
            "export",
            "--run",
            str(recorded_run(lane_run)),
            "--out",
            str(tmp_path / "x"),
            "--format",
            "lerobot",
        )
        assert f"--out {tmp_path / 'x'} is a file, not a directory" in err

    @pytest.mark.parametrize("fmt", ["lerobot", "minari"])
    def test_a_run_without_record_exits_2_naming_the_file(self, lane_run, tmp_path, capsys, fmt):
        source = recorded_run(lane_run)
        for name in ("config.json", "metrics.csv", "learner.pt"):
            (tmp_path / name).write_bytes((source / name).read_bytes())
        err = cli_error(
            capsys, "export", "--run", str(tmp_path), "--out", str(tmp_path / "x"), "--format", fmt
        )
        assert f"{tmp_path / 'meta.json'} is missing" in err

    @pytest.mark.parametrize("damage", ["truncated", "missing"])
    def test_a_damaged_record_exits_2_naming_the_file(self, lane_run, tmp_path, capsys, damage):
        run_dir, message = damaged_copy(recorded_run(lane_run), tmp_path, damage)
        err = cli_error(
            capsys,
            "export",
            "--run",
            str(run_dir),
            "--out",
            str(tmp_path / "x"),
            "--format",
            "lerobot",
        )
        assert message in err
        assert not (tmp_path / "x").exists()

    @pytest.mark.parametrize(
        "command_,flags",
        [
            (
                "export",
                ["--run", "--out", "--format", "--overwrite", "--fps", "--task", "--dataset-id"],
            ),
            ("inspect", ["--run", "--trajectory", "--plot", "--video"]),
        ],
    )
    def test_help_has_a_line_for_every_flag(self, capsys, command_, flags):
        with pytest.raises(SystemExit) as exit_:
            main([command_, "--help"])
        assert exit_.value.code == 0
        lines = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.strip()]
        assert [f for f in flags if f not in lines] == []


PNG = b"\x89PNG\r\n\x1a\n"


def table_row(out: str) -> list[str]:
    """The cells of the last Markdown table row printed."""
    row = [line for line in out.splitlines() if line.startswith("| ")][-1]
    return [cell.strip() for cell in row.strip("|").split("|")]


class TestInspectTrajectory:
    @pytest.mark.parametrize("n", [0, 1])
    def test_the_counts_are_the_trajectory_s_own(self, lane_run, capsys, n):
        run_dir = recorded_run(lane_run)
        main(["inspect", "--run", str(run_dir), "--trajectory", str(n)])
        out = capsys.readouterr().out
        record = load_record(run_dir)
        t = record.trajectory(record.trajectory_indices()[n])
        source = t.get(keys.MIX_SOURCE).reshape(-1)
        expected = [
            len(t),
            *(
                int((source == s).sum())
                for s in (keys.SOURCE_TEACHER, keys.SOURCE_LEARNER, keys.SOURCE_EXPLORER)
            ),
            int(t.get(keys.TEACHER_QUERIED).sum()),
            int(t["next", "out_of_bounds"].sum()),
            int(t["next", "penalty"].sum()),
        ]
        cells = table_row(out)
        assert [int(c) for c in cells[:-1]] == expected
        assert float(cells[-1]) == pytest.approx(float(t["next", "reward"].sum()), abs=0.005)
        env, episode = int(t.get(keys.RECORD_ENV)[0]), int(t.get(keys.RECORD_EPISODE)[0])
        assert f"env {env}, episode {episode}, steps 0..15 (16 steps" in out
        assert f"trajectory {n} of 2" in out
        metrics = rows_of(run_dir / "metrics.csv")[episode]  # one robot: one per episode
        names = ("teacher_steps", "learner_steps", "explorer_steps", "interventions")
        assert [int(metrics[name]) for name in names] == expected[1:5]

    @pytest.mark.parametrize("n", [0, 1])
    def test_the_plot_is_a_png(self, lane_run, tmp_path, capsys, n):
        from PIL import Image

        path = tmp_path / "plots" / f"t{n}.png"
        main(
            [
                "inspect",
                "--run",
                str(recorded_run(lane_run)),
                "--trajectory",
                str(n),
                "--plot",
                str(path),
            ]
        )
        assert f"wrote {path}" in capsys.readouterr().out
        assert path.stat().st_size > 0 and path.read_bytes()[:8] == PNG
        with Image.open(path) as image:
            assert image.format == "PNG" and min(image.size) > 100

    @pytest.mark.parametrize(
        "flags,message",
        [
            (["--trajectory", "2"], "--trajectory 2 is out of range: the record at"),
            (["--trajectory", "-1"], "holds 2 trajectories (0..1)"),
            (["--plot", "t.png"], "--plot needs --trajectory N"),
            (["--video", "t.mp4"], "--video needs --trajectory N"),
            (["--trajectory", "0", "--plot", "t.jpg"], "--plot: t.jpg: the file must end in one"),
            (["--trajectory", "0", "--video", "t.avi"], "--video: t.avi: the file must end in"),
            (["--trajectory", "0", "--video", "t.mp4"], "has no camera frames ('pixels')"),
        ],
    )
    def test_bad_flags_exit_2_naming_them(self, lane_run, capsys, flags, message):
        assert message in cli_error(capsys, "inspect", "--run", str(recorded_run(lane_run)), *flags)

    def test_a_run_without_record_exits_2_naming_the_file(self, tmp_path, capsys):
        err = cli_error(capsys, "inspect", "--run", str(tmp_path), "--trajectory", "0")
        assert f"{tmp_path / 'meta.json'} is missing" in err

    @pytest.mark.parametrize("damage", ["truncated", "missing"])
    def test_a_damaged_record_exits_2_naming_the_file(self, lane_run, tmp_path, capsys, damage):
        run_dir, message = damaged_copy(recorded_run(lane_run), tmp_path, damage)
        assert message in cli_error(capsys, "inspect", "--run", str(run_dir), "--trajectory", "0")

    def test_the_plot_refuses_a_bad_trajectory(self, lane_run, tmp_path):
        record = load_record(recorded_run(lane_run))
        t = record.trajectory(record.trajectory_indices()[0])
        with pytest.raises(ValueError, match=r"non-empty TensorDict \[T\], got batch size \(0,\)"):
            plot_trajectory(t[:0], tmp_path / "t.png")
        with pytest.raises(KeyError, match="position_key 'nowhere' is not in the trajectory"):
            plot_trajectory(t, tmp_path / "t.png", position_key="nowhere")
        assert not (tmp_path / "t.png").exists()

    @pytest.mark.parametrize("suffix", [".mp4", ".gif"])
    def test_the_video_holds_every_camera_frame(self, camera_run, tmp_path, capsys, suffix):
        if suffix == ".mp4":
            pytest.importorskip("imageio_ffmpeg")
        record = load_record(camera_run)
        t = record.trajectory(record.trajectory_indices()[1])
        path = tmp_path / f"t1{suffix}"
        main(["inspect", "--run", str(camera_run), "--trajectory", "1", "--video", str(path)])
        frames = len(t) + 1  # every step's and the one after the last
        assert f"wrote {path} ({frames} frames at 30 fps)" in capsys.readouterr().out
        height, width = t.get(keys.PIXELS).shape[1:3]
        if suffix == ".gif":
            from PIL import Image

            pixels = trajectory_frames(t)
            changes = 1 + int((pixels[1:] != pixels[:-1]).flatten(1).any(1).sum())
            with Image.open(path) as image:  # a GIF shows identical frames in a row as one
                assert image.n_frames == changes and image.size == (width, height)
        else:
            import imageio_ffmpeg

            reader = imageio_ffmpeg.read_frames(str(path))
            meta = next(reader)
            assert tuple(meta["size"]) == (width + width % 2, height + height % 2)
            assert sum(1 for _ in reader) == frames
