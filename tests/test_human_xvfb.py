"""The keyboard teacher in a real window: Xvfb, real X key events from xdotool, the example.

Needs the Debian packages xvfb and xdotool (``.ci/run`` installs them); skipped without them.
The example records every poll of the keyboard (one per env step) to OUT/inputs/RUN.jsonl;
the test watches that file to press and release keys at known steps.
"""

import csv
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.e2e,
    pytest.mark.xvfb,
    pytest.mark.skipif(
        not (shutil.which("Xvfb") and shutil.which("xdotool")),
        reason="needs Xvfb and xdotool (apt-get install xvfb xdotool)",
    ),
]
H = 64


@pytest.fixture(scope="module")
def display():
    number = 90 + os.getpid() % 100
    server = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "800x600x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    socket = Path(f"/tmp/.X11-unix/X{number}")
    for _ in range(100):
        if socket.exists():
            break
        time.sleep(0.05)
    else:
        server.kill()
        pytest.fail(f"Xvfb :{number} did not start")
    yield f":{number}"
    server.kill()
    server.wait()


def child_env(display: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "SDL_VIDEODRIVER"}  # a real window
    return {**env, "DISPLAY": display, "SDL_AUDIODRIVER": "dummy"}


def xdotool(display: str, *args: str) -> None:
    subprocess.run(["xdotool", *args], env=child_env(display), check=True, timeout=30)


def polls(path: Path) -> int:
    return path.read_text().count("\n") if path.exists() else 0


def wait_for(condition, what: str, timeout: float = 120.0, proc=None) -> None:
    deadline = time.time() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the example exited ({proc.returncode}) before {what}")
        if time.time() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.002)


def start_example(display: str, out: Path, *extra: str) -> subprocess.Popen:
    cmd = [
        sys.executable,
        str(ROOT / "examples" / "lane_following.py"),
        "--teacher",
        "human",
        "--input",
        "keyboard",
        "--algorithm",
        "hg-dagger",
        "--episodes",
        "2",
        "--horizon",
        str(H),
        "--epochs",
        "1",
        "--out",
        str(out),
        *extra,
    ]
    return subprocess.Popen(
        cmd, env=child_env(display), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def episode_rows(out: Path) -> list[dict]:
    with (out / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def focus(display: str) -> None:
    """Points at the window: with no window manager, X sends key events to the window under
    the pointer. (The example's is the only window on this display, at the origin.)"""
    xdotool(display, "mousemove", "100", "100")


class TestKeyboardInAWindow:
    def test_the_display_check_passes_on_a_real_display(self, display):
        code = (
            "from torchrl_upms.human.pygame_window import require_display, video_driver\n"
            "require_display('this test')\nprint(video_driver())\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", code], env=child_env(display), capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert done.stdout.splitlines()[-1] == "x11"

    def test_held_keys_are_the_interventions(self, display, tmp_path):
        out = tmp_path / "live"
        shot = tmp_path / "live_view.png"
        proc = start_example(display, out, "--screenshot", str(shot))
        recording = out / "inputs" / "hg-dagger-seed0.jsonl"
        wait_for(recording.exists, "the window", proc=proc)
        focus(display)
        # Episode 0 (the teacher's alone, after the collector's first poll): hold 10 steps;
        # only those are labels.
        wait_for(lambda: polls(recording) >= 1 + 5, "episode 0", proc=proc)
        demo_at = polls(recording)
        xdotool(display, "keydown", "Left", "keydown", "space")  # Left held at every takeover
        wait_for(lambda: polls(recording) >= demo_at + 10, "10 held steps", proc=proc)
        demo_held = polls(recording) - demo_at
        xdotool(display, "keyup", "space", "keyup", "Left")
        # Episode 0 takes H + 1 polls; press 10 steps into episode 1.
        wait_for(lambda: polls(recording) >= H + 1 + 10, "episode 1", proc=proc)
        pressed_at = polls(recording)
        xdotool(display, "keydown", "Left", "keydown", "space")  # Left held at every takeover
        wait_for(lambda: polls(recording) >= pressed_at + 20, "20 held steps", proc=proc)
        released_at = polls(recording)
        xdotool(display, "keyup", "space", "keyup", "Left")
        output, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, output[-3000:]
        rows = episode_rows(out)
        held = released_at - pressed_at
        interventions = int(rows[1]["interventions"])
        assert abs(interventions - held) <= 2, (interventions, held)
        # What the program read: exactly the takeover polls of episode 1.
        import json

        states = [json.loads(line) for line in recording.read_text().splitlines()]
        assert sum(s["takeover"] for s in states[H + 1 :]) == interventions
        assert all(s["command"][0] == -1.0 for s in states if s["takeover"])
        # Episode 0: the teacher acted on every step, but only the held ones are labels.
        demo = sum(s["takeover"] for s in states[1 : H + 1])
        assert abs(demo - demo_held) <= 2, (demo, demo_held)
        assert int(rows[0]["teacher_steps"]) == H
        assert int(rows[0]["interventions"]) == demo == int(rows[0]["dataset_size"])
        # The screenshot (a takeover frame of episode 1) is not blank.
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        from torchrl_upms.human.pygame_window import import_pygame

        pygame = import_pygame()
        image = pygame.surfarray.array3d(pygame.image.load(str(shot)))
        assert image.shape[:2] == (640, 368)
        assert (image.sum(-1) > 100).sum() > 20_000
        # The recording replays to the same metrics.
        again = tmp_path / "replay"
        replay = subprocess.run(
            [
                sys.executable,
                str(ROOT / "examples" / "lane_following.py"),
                "--teacher",
                "human",
                "--input",
                "replay",
                "--replay",
                str(out / "inputs"),
                "--algorithm",
                "hg-dagger",
                "--episodes",
                "2",
                "--horizon",
                str(H),
                "--epochs",
                "1",
                "--out",
                str(again),
            ],
            env=child_env(display),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
        assert (again / "metrics.csv").read_text() == (out / "metrics.csv").read_text()

    def test_escape_stops_with_a_checkpoint(self, display, tmp_path):
        out = tmp_path / "esc"
        proc = start_example(display, out)
        recording = out / "inputs" / "hg-dagger-seed0.jsonl"
        wait_for(recording.exists, "the window", proc=proc)
        focus(display)
        wait_for(lambda: polls(recording) >= H + 1 + 5, "episode 1", proc=proc)
        xdotool(display, "key", "Escape")
        output, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, output[-3000:]
        rows = episode_rows(out)
        assert [r["episode"] for r in rows] == ["0", "1"]
        steps = sum(int(rows[1][f"{who}_steps"]) for who in ("teacher", "learner", "explorer"))
        assert 5 <= steps < H  # episode 1 ended at the ESC step
        assert (out / "checkpoints" / "hg-dagger-seed0" / "checkpoint").is_dir()
