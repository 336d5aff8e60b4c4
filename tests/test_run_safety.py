"""A run folder is the user's data: no command overwrites, deletes, mixes or misreads it.

Real runs of the command (``torchrl-upms train lane``, tiny: state, 2 episodes x 8 steps) in this
process, real damage (files truncated, zeroed, swapped between runs, edited), a real second
process holding a lock; every refusal exits 2 naming the file or flag, and leaves every file of
the output folder byte for byte as it was (``filecmp`` on each, and the same set of files).
"""

import contextlib
import filecmp
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from torchrl_upms._utils.locks import lock_file
from torchrl_upms.cli.main import main
from torchrl_upms.data import export, load_record
from torchrl_upms.data.run_check import check_totals
from torchrl_upms.trainers.checkpoint import read_checkpoint
from torchrl_upms.trainers.run_files import RunMismatchError

LANE = ["--obs", "state", "--episodes", "2", "--horizon", "8", "--eval-envs", "1"]
LANE += ["--epochs", "1", "--threads", "1", "--no-progress"]


def train(out: Path, *flags: str) -> None:
    main(["train", "lane", *LANE, "--out", str(out), *flags])


def refused(capsys, *argv: str) -> str:
    """``torchrl-upms ARGV`` in this process, expected to exit 2 without a traceback: stderr."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(list(argv))
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert "Traceback" not in err
    return err


def train_refused(capsys, out: Path | str, *flags: str) -> str:
    """``train lane`` into ``out`` with ``flags`` (beside :func:`train`), expected refused:
    stderr (:func:`refused`)."""
    return refused(capsys, "train", "lane", *LANE, "--out", str(out), *flags)


def resume_refused(capsys, out: Path, *flags: str) -> str:
    """``train lane --resume --episodes 3`` into ``out`` (with ``flags``), expected refused."""
    return train_refused(capsys, out, "--resume", "--episodes", "3", *flags)


def files(root: Path) -> list[Path]:
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def assert_unchanged(before: Path, after: Path) -> None:
    """Every file of ``before`` (a copy taken earlier) byte-identical in ``after``, no more."""
    assert files(before) == files(after)
    for name in files(before):
        assert filecmp.cmp(before / name, after / name, shallow=False), name


@contextlib.contextmanager
def copy_of(root: Path, tmp_path: Path):
    """``root`` copied to ``tmp_path/out`` (to damage), and a second copy to compare with."""
    out = tmp_path / "out"
    shutil.copytree(root, out)
    yield out


def frozen(out: Path, tmp_path: Path) -> Path:
    """A copy of ``out`` as it is now."""
    shutil.copytree(out, tmp_path / "before")
    return tmp_path / "before"


@contextlib.contextmanager
def held_by_another_process(folder: Path):
    """``folder``'s lock held by a second process (flock, as the command takes it)."""
    lock = lock_file(os.path.abspath(folder))
    code = (
        "import fcntl, os, sys, time\n"
        "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX)\n"
        "os.write(fd, f'{os.getpid()}\\n'.encode())\n"
        "print('held', flush=True)\n"
        "time.sleep(120)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(lock)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
        yield proc.pid
    finally:
        proc.kill()
        proc.wait()
        lock.unlink(missing_ok=True)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """OUT with four finished runs: upms and dagger, seeds 0 and 1."""
    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("base") / "out"
    train(out, "--algorithm", "upms,dagger", "--seeds", "2")
    return out


def run_of(out: Path, name: str = "upms-seed0") -> Path:
    return out / "checkpoints" / name


class TestTrainKeepsRuns:
    def test_a_second_train_into_the_run_is_refused(self, base, tmp_path, capsys):
        with copy_of(base, tmp_path) as out:
            before = frozen(out, tmp_path)
            err = train_refused(capsys, out)
            assert f"{run_of(out)} already holds the run upms-seed0" in err
            assert "--resume" in err and "--replace" in err
            assert_unchanged(before, out)

    @pytest.mark.parametrize("where", ["is", "lies inside"])
    def test_an_out_in_a_run_folder_is_refused(self, base, tmp_path, capsys, where):
        with copy_of(base, tmp_path) as out:
            before = frozen(out, tmp_path)
            target = run_of(out) if where == "is" else run_of(out) / "sub"
            err = train_refused(capsys, target)
            assert f"--out {target} {where} the run folder {run_of(out)}" in err
            assert_unchanged(before, out)

    def test_an_empty_out_is_refused(self, tmp_path, monkeypatch, capsys):
        monkeypatch.chdir(tmp_path)
        assert "--out must name a folder, got ''" in train_refused(capsys, "")
        assert not any(tmp_path.iterdir())

    def test_resume_and_replace_together_are_refused(self, base, tmp_path, capsys):
        with copy_of(base, tmp_path) as out:
            err = train_refused(capsys, out, "--resume", "--replace")
            assert "--resume continues a run and --replace removes it" in err

    def test_replace_removes_the_old_run_whole(self, base, tmp_path, capsys):
        with copy_of(base, tmp_path) as out:
            before = frozen(out, tmp_path)
            old_id = json.loads((run_of(out) / "config.json").read_text())["run_id"]
            train(out, "--replace", "--no-record", "--algorithm", "upms")
            assert not (run_of(out) / "record").exists()  # the old record went with its run
            assert json.loads((run_of(out) / "config.json").read_text())["run_id"] != old_id
            for other in ("dagger-seed0", "upms-seed1", "dagger-seed1"):  # not replaced
                assert_unchanged(run_of(before, other), run_of(out, other))
            err = refused(
                capsys,
                "export",
                "--run",
                str(run_of(out)),
                "--out",
                str(tmp_path / "x"),
                "--format",
                "lerobot",
            )
            assert "No episode record" in err  # not the old run's record as this run's

    @pytest.mark.parametrize(
        "flags,message",
        [
            (["--horizon", "16"], "trainer.horizon: 8 -> 16"),
            (["--map", "loop_empty"], "env.kwargs.map_name: 'udem1' -> 'loop_empty'"),
            (["--obs", "camera"], "env.kwargs.obs: 'state' -> 'camera'"),
        ],
    )
    def test_resume_with_another_protocol_is_refused(self, base, tmp_path, capsys, flags, message):
        with copy_of(base, tmp_path) as out:
            before = frozen(out, tmp_path)
            err = resume_refused(capsys, out, *flags)
            assert message in err and str(run_of(out) / "config.json") in err
            assert_unchanged(before, out)

    @pytest.mark.e2e
    def test_a_second_writer_is_refused_naming_the_lock(self, base, tmp_path, capsys):
        with copy_of(base, tmp_path) as out:
            before = frozen(out, tmp_path)
            with held_by_another_process(run_of(out)) as pid:
                err = train_refused(capsys, out, "--replace", "--algorithm", "upms")
                lock = lock_file(os.path.abspath(run_of(out)))
                assert f"is being written by process {pid} (lock {lock})" in err
            assert_unchanged(before, out)  # --replace removed nothing: refused first


class TestRefusedResume:
    """A refused ``--resume`` leaves the folder byte for byte as it was (config.json too)."""

    @pytest.mark.parametrize(
        "swap,message",
        [
            ("checkpoint", "is of 'dagger', not 'upms'"),
            ("record", "record/meta.json belongs to the run"),
        ],
    )
    def test_another_run_s_file(self, base, tmp_path, capsys, swap, message):
        with copy_of(base, tmp_path) as out:
            donor = "dagger-seed0" if swap == "checkpoint" else "upms-seed1"
            shutil.rmtree(run_of(out) / swap)
            shutil.copytree(run_of(out, donor) / swap, run_of(out) / swap)
            before = frozen(out, tmp_path)
            err = resume_refused(capsys, out, "--algorithm", "upms")
            assert message in err
            assert_unchanged(before, out)

    def test_a_changed_record_file(self, base, tmp_path, capsys):
        with copy_of(base, tmp_path) as out:
            source = run_of(out) / "record" / "rows" / "mix" / "source.memmap"
            assert any(source.read_bytes())  # episode 1: the learner drove
            source.write_bytes(bytes(source.stat().st_size))  # zeroed, the same size
            before = frozen(out, tmp_path)
            err = resume_refused(capsys, out, "--algorithm", "upms")
            assert f"The record file {source} changed" in err
            assert_unchanged(before, out)


def damage(run_dir: Path, how: str, donor: Path) -> str:
    """Damages the run's record ``how``; the text the refusal must hold."""
    record = run_dir / "record"
    if how == "rows-cut":
        meta = json.loads((record / "meta.json").read_text())
        meta["rows"] = 3
        (record / "meta.json").write_text(json.dumps(meta))
        return f"{record / 'meta.json'} counts 3 rows but its committed appends hold 16"
    if how == "source-zeroed":
        source = record / "rows" / "mix" / "source.memmap"
        source.write_bytes(bytes(source.stat().st_size))  # every frame the teacher's
        return f"The record file {source} changed"
    shutil.rmtree(record)  # another run's record (same shapes, another seed)
    shutil.copytree(donor / "record", record)
    return f"{record / 'meta.json'} belongs to the run"


class TestRecordBound:
    def test_one_run_id_and_every_append_checksummed(self, base):
        run_dir = run_of(base)
        config = json.loads((run_dir / "config.json").read_text())
        meta = json.loads((run_dir / "record" / "meta.json").read_text())
        state = read_checkpoint(run_dir / "checkpoint")
        assert config["run_id"] == meta["run_id"] == state["run_id"]
        spans = [(a["start"], a["end"], a["episode"]) for a in meta["appends"]]
        assert spans == [(0, 8, 0), (8, 16, 1)]  # one per episode's commit
        append = meta["appends"][1]
        assert {"action.memmap", "mix/source.memmap", "observation.memmap"} <= set(append["sha256"])
        ids = {
            json.loads((run_of(base, n) / "config.json").read_text())["run_id"]
            for n in ("upms-seed0", "upms-seed1", "dagger-seed0", "dagger-seed1")
        }
        assert len(ids) == 4

    @pytest.mark.parametrize("how", ["rows-cut", "source-zeroed", "swapped"])
    @pytest.mark.parametrize("command", ["export", "inspect"])
    def test_a_changed_record_is_refused(self, base, tmp_path, capsys, how, command):
        with copy_of(base, tmp_path) as out:
            message = damage(run_of(out), how, run_of(out, "upms-seed1"))
            before = frozen(out, tmp_path)
            argv = ["--run", str(run_of(out))]
            if command == "export":
                argv += ["--out", str(tmp_path / "x"), "--format", "lerobot"]
            assert message in refused(capsys, command, *argv)
            assert_unchanged(before, out)
            assert not (tmp_path / "x").exists()

    @pytest.mark.parametrize("count", ["frames", "teacher_steps", "interventions"])
    def test_counts_other_than_the_run_s_are_refused(self, base, count):
        record = load_record(run_of(base))
        metrics = read_checkpoint(run_of(base) / "checkpoint")["metrics"]
        check_totals(record, metrics, "state.pt")  # the run's own: agree
        forged = [{**row, count: int(row[count]) + 1} for row in metrics]
        with pytest.raises(RunMismatchError, match="in episode 0, the run counts"):
            check_totals(record, forged, "state.pt")


class TestExportKeepsRuns:
    @pytest.mark.parametrize("target", ["run", "record", "out", "inside-run"])
    @pytest.mark.parametrize("source", ["run", "record"])
    def test_never_over_its_source_or_a_run(self, base, tmp_path, capsys, target, source):
        pytest.importorskip("pyarrow")
        with copy_of(base, tmp_path) as out:
            before = frozen(out, tmp_path)
            run_dir = run_of(out)
            where = {
                "run": run_dir,
                "record": run_dir / "record",
                "out": out,
                "inside-run": run_dir / "lerobot",
            }[target]
            src = run_dir if source == "run" else run_dir / "record"
            err = refused(
                capsys,
                "export",
                "--run",
                str(src),
                "--out",
                str(where),
                "--format",
                "lerobot",
                "--overwrite",
            )
            assert f"--out {where}" in err
            assert_unchanged(before, out)

    def test_overwrite_replaces_only_a_previous_export(self, base, tmp_path, capsys):
        pytest.importorskip("pyarrow")
        other = tmp_path / "other"
        shutil.copytree(run_of(base, "dagger-seed0"), other / "checkpoints" / "dagger-seed0")
        before = frozen(other, tmp_path)
        argv = ["export", "--run", str(run_of(base)), "--format", "lerobot", "--overwrite"]
        err = refused(capsys, *argv, "--out", str(other))  # a folder of runs, not an export
        assert "is not an export" in err
        assert_unchanged(before, other)
        main([*argv, "--out", str(tmp_path / "lr")])
        main([*argv, "--out", str(tmp_path / "lr")])  # its own previous export: replaced
        assert (tmp_path / "lr" / ".torchrl_upms_export.json").is_file()

    @pytest.mark.e2e
    def test_a_second_export_to_one_target_is_refused(self, base, tmp_path, capsys):
        pytest.importorskip("pyarrow")
        target = tmp_path / "lr"
        with held_by_another_process(target) as pid:
            with pytest.raises(Exception, match=f"being written by process {pid}"):
                export(run_of(base), target)
            err = refused(
                capsys,
                "export",
                "--run",
                str(run_of(base)),
                "--out",
                str(target),
                "--format",
                "lerobot",
            )
            assert f"The export target {target} is being written by process {pid}" in err
        assert not target.exists()


class TestLoadLearnerNamesItsFile:
    RECIPE = "the recipe torchrl_upms.modules.models.make_state_learner(obs_dim=7)"

    @pytest.mark.parametrize(
        "how,message",
        [
            ("empty", "learner.pt is empty: no weights for {recipe}"),
            ("truncated", "learner.pt cannot be read (truncated or damaged)"),
            ("other-shape", "learner.pt does not fit {recipe}: Error(s) in loading state_dict"),
            ("not-a-state-dict", "learner.pt holds a Tensor, not a state_dict for {recipe}"),
        ],
    )
    def test_a_bad_learner_file(self, base, tmp_path, capsys, how, message):
        from torchrl_upms.data.learner_io import load_learner
        from torchrl_upms.modules.models import make_state_learner

        run_dir = tmp_path / "run"
        shutil.copytree(run_of(base), run_dir)
        weights = run_dir / "learner.pt"
        if how == "empty":
            weights.write_bytes(b"")
        elif how == "truncated":
            weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
        elif how == "other-shape":
            torch.save(make_state_learner(5).state_dict(), weights)
        else:
            torch.save(torch.zeros(3), weights)
        message = message.format(recipe=self.RECIPE)
        with pytest.raises(ValueError) as err:
            load_learner(run_dir)
        assert str(weights) in str(err.value) and message in str(err.value)
        before = frozen(run_dir, tmp_path)
        assert message in refused(capsys, "eval", "--run", str(run_dir))  # the command: exit 2
        assert_unchanged(before, run_dir)


def lerobot_demos(base: Path, tmp_path: Path, change) -> Path:
    """The base run exported to LeRobot, its parquet rows changed by ``change(table)``."""
    pq = pytest.importorskip("pyarrow.parquet")
    out = tmp_path / "demos"
    export(run_of(base), out)
    (file,) = (out / "data").glob("chunk-*/file-*.parquet")
    pq.write_table(change(pq.read_table(file)), file)
    return out


def with_value(table, column: str, row: int, value: float):
    """``table`` with the first entry of ``column``'s row ``row`` set to ``value``."""
    import numpy as np
    import pyarrow as pa

    data = np.array(table.column(column).to_pylist(), dtype=np.float32)
    data.reshape(len(data), -1)[row, 0] = value
    array = pa.array(data.tolist(), type=table.schema.field(column).type)
    return table.set_column(table.schema.get_field_index(column), column, array)


class TestDemonstrationsCheckedWhole:
    @pytest.mark.parametrize(
        "column,value,message",
        [
            ("observation.state", float("nan"), "'observation' is not finite at row 5"),
            ("observation.state", float("inf"), "'observation' is not finite at row 5"),
            ("action", float("nan"), "'label' is not finite at row 5"),
            ("action", 50.0, "'label' is outside the action spec's bounds"),
        ],
    )
    def test_a_bad_value_is_refused_naming_its_row(
        self, base, tmp_path, capsys, column, value, message
    ):
        demos = lerobot_demos(base, tmp_path, lambda t: with_value(t, column, 5, value))
        out = tmp_path / "new"
        err = train_refused(capsys, out, "--demos", str(demos), "--demos-label", "executed")
        assert f"--demos {demos}: The demonstrations' {message}" in err
        if "bounds" in message:
            assert "at row 5 (of 16 rows): [50.0" in err
        assert not out.exists() or files(out) == []  # no run written

    def test_an_empty_dataset_is_refused(self, base, tmp_path, capsys):
        demos = lerobot_demos(base, tmp_path, lambda t: t.slice(0, 0))
        err = train_refused(capsys, tmp_path / "new", "--demos", str(demos))
        assert f"The LeRobot dataset at {demos} holds no frame (an empty dataset)" in err

    def test_another_run_s_record_is_refused(self, base, tmp_path, capsys):
        with copy_of(base, tmp_path) as out:
            message = damage(run_of(out), "swapped", run_of(out, "upms-seed1"))
            err = train_refused(capsys, tmp_path / "new", "--demos", str(run_of(out)))
            assert message in err


class TestSmallCases:
    @pytest.mark.parametrize(
        "flags,message",
        [
            (
                ["--screenshot", "view.png"],
                "--screenshot applies to --teacher human only, not script",
            ),
            (["--takeover", "toggle"], "--takeover applies to --teacher human only, not script"),
            (["--no-view"], "--no-view applies to --teacher human only, not script"),
            (
                ["--teacher", "simulated-human", "--input", "gamepad"],
                "--input applies to --teacher human only, not simulated-human",
            ),
            (
                ["--reaction-delay", "0.2"],
                "--reaction-delay applies to --teacher simulated-human only, not script",
            ),
            (
                [
                    "--teacher",
                    "human",
                    "--input",
                    "replay",
                    "--replay",
                    ".",
                    "--screenshot",
                    "a.png",
                ],
                "--screenshot saves the live view: not with --no-view or --input replay",
            ),
            (
                ["--fleet-robots", "2", "--fleet-priority-params", "order=CU,order=UC"],
                "order is given twice in 'order=CU,order=UC'",
            ),
        ],
    )
    def test_a_flag_that_does_not_apply_is_refused(self, tmp_path, capsys, flags, message):
        out = tmp_path / "out"
        assert message in train_refused(capsys, out, *flags)
        assert not out.exists()

    def test_export_to_an_empty_out_is_refused(self, base, tmp_path, monkeypatch, capsys):
        monkeypatch.chdir(tmp_path)
        err = refused(
            capsys, "export", "--run", str(run_of(base)), "--out", "", "--format", "lerobot"
        )
        assert "--out must name a directory, got ''" in err
        assert not any(tmp_path.iterdir())

    def test_a_missing_extra_is_named_in_one_line(self, tmp_path, capsys):
        if importlib.util.find_spec("metadrive") is not None:
            pytest.skip("MetaDrive is installed here")
        err = refused(capsys, "train", "metadrive", "--out", str(tmp_path / "out"))
        line = "metadrive needs the metadrive extra (MetaDrive; metadrive is not installed): "
        assert err.splitlines()[-1].endswith(line + "pip install 'torchrl_upms[metadrive]'")
        assert not (tmp_path / "out").exists()

    @pytest.mark.parametrize("command", [["train", "car-racing"], ["teach", "--env", "car-racing"]])
    def test_box2d_absent_is_named(self, tmp_path, monkeypatch, capsys, command):
        monkeypatch.setitem(sys.modules, "Box2D", None)  # as Python sees a package not installed
        err = refused(capsys, *command, "--out", str(tmp_path / "out"))
        assert "car-racing needs the box2d extra" in err.splitlines()[-1]
        assert "pip install 'torchrl_upms[box2d]'" in err


KILLED_EXPORT = """
import sys
from torchrl_upms.cli.main import main
main(["export", "--run", sys.argv[1], "--out", sys.argv[2], "--format", "lerobot",
      "--overwrite"])
"""


@pytest.mark.e2e
@pytest.mark.slow  # a second process (the command's imports)
class TestKilled:
    def test_a_killed_export_leaves_the_run_and_the_previous_export(self, base, tmp_path):
        pytest.importorskip("pyarrow")
        with copy_of(base, tmp_path) as out:
            target, partial = tmp_path / "lr", tmp_path / ".lr.partial"
            export(run_of(out, "dagger-seed0"), target)  # a previous export, to be replaced
            before, previous = frozen(out, tmp_path), tmp_path / "previous"
            shutil.copytree(target, previous)
            for _ in range(5):  # until it is killed while it writes (not after it finished)
                proc = subprocess.Popen(
                    [sys.executable, "-c", KILLED_EXPORT, str(run_of(out)), str(target)]
                )
                while not partial.exists() and proc.poll() is None:
                    time.sleep(0.001)
                if proc.poll() is None:
                    os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=60)
                if proc.returncode == -signal.SIGKILL:
                    break
                assert proc.returncode == 0, proc.returncode  # not refused: it finished first
                shutil.rmtree(target)  # it finished first: the previous export again
                shutil.copytree(previous, target)
            assert proc.returncode == -signal.SIGKILL  # killed while it wrote
            assert_unchanged(before, out)  # the run: byte for byte
            assert_unchanged(previous, target)  # the previous export too
            main(
                [
                    "export",
                    "--run",
                    str(run_of(out)),
                    "--out",
                    str(target),
                    "--format",
                    "lerobot",
                    "--overwrite",
                ]
            )
            assert not partial.exists()  # the next export cleans up, past the dead lock


class TestUnderTheLock:
    def test_a_run_written_since_the_flags_were_checked_is_refused(self, base, tmp_path, capsys):
        """Two commands into one new run folder both pass the flags' check; the second to take
        the lock finds the first one's run there and is refused (the recipe's own call)."""
        from torchrl_upms.cli.recipes import lane

        with copy_of(base, tmp_path) as out:
            args = lane.parse_args([*LANE, "--out", str(tmp_path / "fresh"), "--algorithm", "upms"])
            args.out = str(out)  # checked while empty: meanwhile a run was written there
            before = frozen(out, tmp_path)
            with pytest.raises(SystemExit) as exit_:
                lane.run(args, None)
            assert exit_.value.code == 2
            err = capsys.readouterr().err
            assert f"{run_of(out)} already holds a run: pass --resume" in err
            assert "Traceback" not in err
            assert_unchanged(before, out)
