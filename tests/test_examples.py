"""The examples run end to end (2 short episodes) and write their outputs.

Each runs as a user would run it: ``python examples/NAME.py ...`` in a fresh process. The
real-simulator and CarRacing runs need their extras and are marked (skipped without them).
"""

import csv
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # fresh processes: CI runs them (-m e2e)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def run_example(name: str, tmp_path: Path, *args: str, timeout: int = 600) -> str:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}  # headless
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), "--out", str(tmp_path / "out"), *args],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout


def read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def needs(module: str, extra: str):
    return pytest.mark.skipif(
        importlib.util.find_spec(module) is None,
        reason=f"{module} (the {extra} extra) is not installed in this venv",
    )


class TestLaneFollowing:
    def test_built_in_env(self, tmp_path):
        stdout = run_example(
            "lane_following.py",
            tmp_path,
            *("--obs", "state", "--episodes", "2", "--horizon", "16", "--eval-envs", "1"),
            *("--epochs", "1", "--algorithm", "upms,dagger"),
        )
        assert "Table I style" in stdout
        rows = read_rows(tmp_path / "out" / "metrics.csv")
        assert [(r["algorithm"], r["episode"]) for r in rows] == [
            ("upms", "0"),
            ("upms", "1"),
            ("dagger", "0"),
            ("dagger", "1"),
        ]
        assert rows[0]["interventions"] == "16"  # episode 0: the teacher, 1 robot x 16 steps
        assert (tmp_path / "out" / "fig3.png").stat().st_size > 0

    @pytest.mark.duckietown
    @needs("gym_duckietown", "duckietown")
    def test_real_simulator(self, tmp_path):
        stdout = run_example(
            "lane_following.py",
            tmp_path,
            *("--env", "duckietown", "--algorithm", "upms-ne-sl", "--episodes", "2"),
            *("--horizon", "32", "--eval-envs", "1", "--epochs", "1", "--threads", "1"),
        )
        assert "upms-ne-sl" in stdout
        rows = read_rows(tmp_path / "out" / "metrics.csv")
        assert [r["episode"] for r in rows] == ["0", "1"]
        assert rows[0]["interventions"] == "32"
        assert rows[1]["eval_out_of_bounds"] != ""  # the simulator reports it
        assert (tmp_path / "out" / "fig3.png").stat().st_size > 0


class TestPendulum:
    @pytest.mark.parametrize("backend", ["direct", "process"])
    def test_two_episodes(self, tmp_path, backend):
        stdout = run_example(
            "pendulum.py",
            tmp_path,
            *("--episodes", "2", "--horizon", "20", "--num-envs", "2", "--eval-envs", "2"),
            *("--epochs", "1", "--backend", backend),
        )
        assert "expert queries" in stdout and "learner alone" in stdout
        rows = read_rows(tmp_path / "out" / "metrics.csv")
        frames = 2 * 20 * (2 if backend == "process" else 1)  # envs x steps x workers
        steps = ("teacher_steps", "learner_steps", "explorer_steps")
        assert [sum(int(r[k]) for k in steps) for r in rows] == [frames, frames]
        assert rows[0]["interventions"] == str(frames)
        assert rows[0]["safety_violations"] == ""  # Pendulum has no out_of_bounds: unavailable
        assert rows[-1]["eval_return"] != ""


@pytest.mark.box2d
@needs("Box2D", "box2d")
class TestCarRacing:
    def test_two_episodes(self, tmp_path):
        stdout = run_example(
            "car_racing.py",
            tmp_path,
            *("--episodes", "2", "--horizon", "40", "--eval-episodes", "1", "--epochs", "1"),
        )
        assert "expert queries" in stdout
        rows = read_rows(tmp_path / "out" / "metrics.csv")
        assert [r["episode"] for r in rows] == ["0", "1"]
        assert rows[0]["interventions"] == "40"
        assert rows[0]["safety_violations"] != ""  # CarRacing writes out_of_bounds


class TestGymnasiumTasks:
    """The discrete-action examples: a categorical learner, the env's own episodes counted."""

    @pytest.mark.parametrize(
        "name, extra",
        [
            ("cart_pole.py", []),
            pytest.param("lunar_lander.py", [], marks=[pytest.mark.box2d, needs("Box2D", "box2d")]),
            pytest.param(
                "lunar_lander.py",
                ["--continuous"],
                marks=[pytest.mark.box2d, needs("Box2D", "box2d")],
            ),
        ],
        ids=["cart_pole", "lunar_lander", "lunar_lander_continuous"],
    )
    def test_two_episodes(self, tmp_path, name, extra):
        stdout = run_example(
            name,
            tmp_path,
            *extra,
            *("--episodes", "2", "--horizon", "60", "--eval-envs", "2", "--eval-horizon", "80"),
            *("--epochs", "1", "--algorithm", "upms-ne"),
        )
        assert "expert queries" in stdout and "teacher alone" in stdout
        rows = read_rows(tmp_path / "out" / "metrics.csv")
        assert [r["episode"] for r in rows] == ["0", "1"]
        assert rows[0]["interventions"] == "60"
        assert rows[-1]["safety_violations"] != ""  # the crash, the fall: out_of_bounds


class TestTable1Jobs:
    @pytest.mark.slow
    def test_jobs_give_the_counts_of_one_job_at_the_same_threads(self, tmp_path):
        script = EXAMPLES.parent / "benchmarks" / "table1.py"
        short = ["--algorithms", "upms,dagger", "--seeds", "2", "--episodes", "2"]
        short += ["--horizon", "32", "--epochs", "1", "--eval-horizon", "16", "--eval-envs", "1"]
        rows = {}
        for name, extra in [("jobs2", ["--jobs", "2"]), ("serial", ["--threads", "1"])]:
            proc = subprocess.run(
                [sys.executable, str(script), *short, *extra, "--out", str(tmp_path / name)],
                cwd=tmp_path,
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert proc.returncode == 0, proc.stderr[-4000:]
            assert "4 runs in" in proc.stdout
            rows[name] = read_rows(tmp_path / name / "metrics.csv")
        assert len(rows["jobs2"]) == 8  # 2 algorithms x 2 seeds x 2 episodes
        assert rows["jobs2"] == rows["serial"]
