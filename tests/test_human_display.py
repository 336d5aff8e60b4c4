"""A person's run with no display fails fast, naming the fix; runs nobody watches do not need one.

Every case is a fresh process (pygame's display is process-wide), with ``DISPLAY`` and
``WAYLAND_DISPLAY`` removed: SDL then has only its headless drivers (``offscreen``, or
``dummy`` when asked for).
"""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "lane_following.py"
H = 16


def headless_env(driver: str | None) -> dict:
    drop = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    env.update(SDL_AUDIODRIVER="dummy", PYTHONPATH=str(ROOT))
    if driver is not None:
        env["SDL_VIDEODRIVER"] = driver
    return env


def example(out: Path, *flags: str, driver: str | None = None) -> subprocess.CompletedProcess:
    cmd = [
        sys.executable,
        str(EXAMPLE),
        "--obs",
        "state",
        "--episodes",
        "2",
        "--horizon",
        str(H),
        "--epochs",
        "1",
        "--eval-envs",
        "1",
        "--out",
        str(out),
        *flags,
    ]
    return subprocess.run(
        cmd, env=headless_env(driver), capture_output=True, text=True, timeout=300, cwd=ROOT
    )


@pytest.mark.e2e
class TestNoDisplayIsAnError:
    @pytest.mark.parametrize(
        "driver, flags, fixes",
        [
            (None, ("--input", "keyboard"), ["DISPLAY", "--input replay"]),
            ("dummy", ("--input", "keyboard"), ["DISPLAY", "--input replay"]),
            ("offscreen", ("--input", "keyboard", "--no-view"), ["DISPLAY", "--input replay"]),
            ("dummy", ("--input", "gamepad"), ["DISPLAY", "--input replay", "--no-view"]),
        ],
    )
    def test_the_example_exits_before_any_work(self, tmp_path, driver, flags, fixes):
        out = tmp_path / "run"
        done = example(out, "--teacher", "human", *flags, driver=driver)
        assert done.returncode == 2, done.stdout[-2000:] + done.stderr[-2000:]
        message = done.stderr.splitlines()[-1]
        assert "needs a window a person can see" in message
        assert repr(driver or "offscreen") in message  # the driver SDL had
        for fix in fixes:
            assert fix in message
        assert not out.exists()  # no run folder, no recording

    def test_a_gamepad_without_a_view_needs_no_display(self, tmp_path):
        """No window is asked for: the run gets past the display check (to the gamepad)."""
        done = example(tmp_path / "run", "--teacher", "human", "--input", "gamepad", "--no-view")
        assert done.returncode != 0
        assert "No gamepad found" in done.stderr and "window a person" not in done.stderr

    @pytest.mark.parametrize(
        "make", ["KeyboardInput()", "LiveView()", "TeachingSession(ScriptedInput([]), None)"]
    )
    def test_a_window_falling_back_to_offscreen_is_an_error(self, make):
        code = (
            "from torchrl_upms.human.input import ScriptedInput\n"
            "from torchrl_upms.human.keyboard import KeyboardInput\n"
            "from torchrl_upms.human.session import TeachingSession\n"
            "from torchrl_upms.human.view import LiveView\n"
            f"{make}\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code], env=headless_env(None), capture_output=True, text=True
        )
        assert done.returncode == 1
        last = done.stderr.strip().splitlines()[-1]
        assert last.startswith("RuntimeError: A pygame window needs a window a person can see")
        assert "'offscreen'" in last and "DISPLAY" in last

    def test_a_display_that_cannot_be_opened_is_named(self):
        code = "from torchrl_upms.human.keyboard import KeyboardInput\nKeyboardInput()\n"
        env = {**headless_env(None), "DISPLAY": ":4321"}  # no X server there
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        assert done.returncode == 1
        assert "DISPLAY=':4321' could not be opened" in done.stderr.strip().splitlines()[-1]

    def test_a_dummy_window_asked_for_is_given(self):
        code = (
            "from torchrl_upms.human.keyboard import KeyboardInput\n"
            "import pygame\nKeyboardInput()\nprint(pygame.display.get_driver())\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code], env=headless_env("dummy"), capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert done.stdout.splitlines()[-1] == "dummy"


def takeover_recording(path: Path, held: set[int], polls: int) -> Path:
    """A recording (as the example writes one) holding the takeover, steering left, on the
    polls in ``held``."""
    lines = []
    for i in range(polls):
        state = {"command": [-1.0, 0.0] if i in held else [0.0, 0.0], "takeover": i in held}
        lines.append(json.dumps({**state, "presses": 0, "pause": False, "quit": False}))
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.e2e
class TestRunsNobodyWatches:
    """Replayed and simulated teachers run headless; a replay aggregates only takeover rows."""

    HELD = {2, 3, 4, 5, 9, 10, H + 1 + 3, H + 1 + 4}  # 6 steps of episode 0, 2 of episode 1

    def test_a_replay_aggregates_only_the_takeover_steps(self, tmp_path):
        recording = takeover_recording(tmp_path / "in.jsonl", self.HELD, 1 + 2 * H)
        out = tmp_path / "run"
        done = example(
            out,
            "--teacher",
            "human",
            "--input",
            "replay",
            "--replay",
            str(recording),
            "--algorithm",
            "hg-dagger,dagger",
        )
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
        with (out / "metrics.csv").open() as f:
            rows = list(csv.DictReader(f))
        by_episode = {0: sum(1 <= i <= H for i in self.HELD), 1: sum(i > H for i in self.HELD)}
        assert by_episode == {0: 6, 1: 2}
        for row in rows:
            episode = int(row["episode"])
            assert int(row["interventions"]) == by_episode[episode], row
            aggregated = sum(by_episode[e] for e in range(episode + 1))
            assert int(row["dataset_size"]) == aggregated, row
        assert [int(r["teacher_steps"]) for r in rows if r["episode"] == "0"] == [H, H]

    def test_a_simulated_human_runs_headless(self, tmp_path):
        done = example(
            tmp_path / "run",
            "--teacher",
            "simulated-human",
            "--reaction-delay",
            "0.1",
            "--algorithm",
            "hg-dagger",
        )
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
