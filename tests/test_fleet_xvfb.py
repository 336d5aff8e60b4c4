"""A person teaching a fleet in a real window: Xvfb, real X key events from xdotool, the example.

The lane example with ``--fleet-robots 8 --fleet-teachers 2 --teacher human``: the person is
teacher 0 beside one scripted teacher. The test watches the recording of the keyboard's polls
(one per env step) to press keys at known steps: TAB (the top of the queue), SPACE held with
the steering keys (take over: the robot is driven off the road), R (its hard reset), BACKSPACE
(release). Needs the Debian packages xvfb and xdotool; skipped without them.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from test_human_xvfb import display, focus, polls, wait_for, xdotool  # noqa: F401

from torchrl_upms import keys
from torchrl_upms.data.record import load_record

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.e2e,
    pytest.mark.xvfb,
    pytest.mark.skipif(
        not (shutil.which("Xvfb") and shutil.which("xdotool")),
        reason="needs Xvfb and xdotool (apt-get install xvfb xdotool)",
    ),
]
H, N, T_R = 60, 8, 5
RUN = "hg-dagger-seed0"


def child_env(server: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "SDL_VIDEODRIVER"}  # a real window
    return {**env, "DISPLAY": server, "SDL_AUDIODRIVER": "dummy", "PYTHONPATH": str(ROOT)}


def example(out: Path, *flags: str) -> list[str]:
    return [
        sys.executable,
        str(ROOT / "examples" / "lane_following.py"),
        "--algorithm",
        "hg-dagger",
        "--obs",
        "state",
        "--fleet-robots",
        str(N),
        "--fleet-teachers",
        "2",
        "--fleet-min-time",
        "5",
        "--fleet-reset-time",
        str(T_R),
        "--episodes",
        "2",
        "--horizon",
        str(H),
        "--epochs",
        "1",
        "--eval-envs",
        "1",
        "--threads",
        "1",
        "--teacher",
        "human",
        "--out",
        str(out),
        *flags,
    ]


def episode_steps(out: Path, episode: int):
    steps = load_record(out / "checkpoints" / RUN).steps()
    return steps[steps.get(("record", "episode")).reshape(-1) == episode]


class TestAFleetTaughtInAWindow:
    def test_jump_take_over_reset_release(self, display, tmp_path):  # noqa: F811
        out, shot = tmp_path / "live", tmp_path / "fleet_view.png"
        proc = subprocess.Popen(
            example(out, "--input", "keyboard", "--screenshot", str(shot)),
            env=child_env(display),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        recording = out / "inputs" / f"{RUN}.jsonl"
        wait_for(recording.exists, "the window", proc=proc)
        focus(display)
        # Episode 1's steps are polls H + 1 ..: the collector polled once before episode 0.
        wait_for(lambda: polls(recording) >= H + 1 + 3, "episode 1", proc=proc)
        xdotool(display, "key", "Tab")  # attend the top of the queue
        wait_for(lambda: polls(recording) >= H + 1 + 6, "the jump", proc=proc)
        xdotool(display, "keydown", "Left", "keydown", "Up", "keydown", "space")  # off the road
        held_at = polls(recording)
        wait_for(lambda: polls(recording) >= held_at + 25, "25 held steps", proc=proc)
        xdotool(display, "keyup", "space", "keyup", "Up", "keyup", "Left")
        wait_for(lambda: polls(recording) >= held_at + 28, "the release of the keys", proc=proc)
        xdotool(display, "key", "r")  # the hard reset of the robot, now idle
        reset_at = polls(recording)
        wait_for(lambda: polls(recording) >= reset_at + T_R + 3, "the reset", proc=proc)
        xdotool(display, "key", "BackSpace")  # release the robot
        output, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, output[-3000:]

        states = [json.loads(line) for line in recording.read_text().splitlines()]
        asked = [(i, r) for i, s in enumerate(states) for r in s.get("requests", [])]
        assert [r for _, r in asked] == ["next", "reset", "release"], asked
        step_of = {r: i - (H + 1) for i, r in asked}  # the poll of each request: its step
        held = torch.tensor([s["takeover"] for s in states[H + 1 : 2 * H + 1]])
        steps = episode_steps(out, 1)
        mine = steps.get(keys.FLEET_TEACHER).reshape(-1) == 0
        robots = set(steps.get(("record", "env")).reshape(-1)[mine].tolist())
        assert len(robots) == 1, robots  # one robot, from the jump to the release
        robot = robots.pop()
        rows = steps[steps.get(("record", "env")).reshape(-1) == robot]
        rows = rows[torch.argsort(rows.get(("record", "step")).reshape(-1))]
        attended = rows.get(keys.FLEET_TEACHER).reshape(-1) == 0
        assert attended.nonzero().flatten().tolist() == list(
            range(step_of["next"], step_of["release"])
        )
        # Taken over: the held steps on the robot are the person's labels, until it idles.
        idle = rows.get(keys.FLEET_IDLE).reshape(-1)
        labels = rows.get(("record", "aggregated")).reshape(-1) & attended
        assert torch.equal(labels, held & attended & ~idle)
        assert int(labels.sum()) >= 5
        # Off the road while driven, then idle until the reset the person asked for: T_R steps.
        assert bool(rows.get(keys.next_key(keys.OUT_OF_BOUNDS)).reshape(-1)[attended].any())
        done = rows.get(keys.FLEET_RESET_DONE).reshape(-1) & attended
        done = done.nonzero().flatten().tolist()
        assert done == [step_of["reset"] + T_R - 1]
        assert bool(idle[step_of["reset"] - 1]) and not bool(idle[done[0] + 1])
        # Released: the allocation gives the person no robot for the rest of the episode.
        assert not bool(mine[steps.get(("record", "step")).reshape(-1) >= step_of["release"]].any())
        with (out / "logs" / RUN / "scalars" / "fleet_hard_resets.csv").open() as f:
            resets = {int(float(e)): float(v) for e, v in csv.reader(f)}
        assert resets[1] >= 1
        # The window: a frame of the takeover (the person's robot ringed), not blank.
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        from torchrl_upms.human.fleet_draw import PERSON
        from torchrl_upms.human.pygame_window import import_pygame

        pygame = import_pygame()
        image = pygame.surfarray.array3d(pygame.image.load(str(shot)))
        assert image.shape[:2] == (720, 480)
        assert (image.sum(-1) > 100).sum() > 20_000
        assert int((image == PERSON).all(-1).sum()) > 20
        # The recording replays to the same metrics, with no window.
        again = tmp_path / "replay"
        replay = subprocess.run(
            example(again, "--input", "replay", "--replay", str(out / "inputs")),
            env=child_env(display),
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert replay.returncode == 0, replay.stdout[-3000:] + replay.stderr[-3000:]
        assert (again / "metrics.csv").read_text() == (out / "metrics.csv").read_text()
