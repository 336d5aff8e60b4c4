"""A person teaching on MetaDrive in a real window: ``torchrl-upms teach --env metadrive`` under
Xvfb, real X key events from xdotool, MetaDrive's top-down view in the live window.

The recording of the keyboard's polls (one per env step) tells the test when to hold SPACE
(take over) with RIGHT (steer right: MetaDrive's steering is negative to the right). Needs the
metadrive extra and the Debian packages xvfb and xdotool; skipped without them.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from test_human_xvfb import child_env, display, focus, polls, wait_for, xdotool  # noqa: F401

pytest.importorskip("metadrive", reason="MetaDrive (the metadrive extra) is not installed")
ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.metadrive,
    pytest.mark.e2e,
    pytest.mark.xvfb,
    pytest.mark.timeout(600),
    pytest.mark.skipif(
        not (shutil.which("Xvfb") and shutil.which("xdotool")),
        reason="needs Xvfb and xdotool (apt-get install xvfb xdotool)",
    ),
]
H = 40
RUN = "hg-dagger-seed0"


class TestTeachMetaDriveInAWindow:
    def test_held_keys_take_over(self, display, tmp_path):  # noqa: F811
        out, shot = tmp_path / "live", tmp_path / "metadrive_view.png"
        command = [
            sys.executable,
            "-m",
            "torchrl_upms.cli.main",
            "teach",
            "--env",
            "metadrive",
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
            "--num-envs",
            "1",
            "--test-maps",
            "0",
            "--no-progress",
            "--screenshot",
            str(shot),
            "--out",
            str(out),
        ]
        environ = {**child_env(display), "PYTHONPATH": str(ROOT)}
        proc = subprocess.Popen(
            command, env=environ, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        recording = out / "inputs" / f"{RUN}.jsonl"
        wait_for(recording.exists, "the window", timeout=300, proc=proc)
        focus(display)
        # Episode 0 takes H + 1 polls; hold 10 steps into episode 1.
        wait_for(lambda: polls(recording) >= H + 1 + 10, "episode 1", timeout=300, proc=proc)
        pressed_at = polls(recording)
        xdotool(display, "keydown", "Right", "keydown", "space")
        wait_for(lambda: polls(recording) >= pressed_at + 12, "12 held steps", proc=proc)
        released_at = polls(recording)
        xdotool(display, "keyup", "space", "keyup", "Right")
        output, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, output[-3000:]
        runs = json.loads((out / "test_maps.json").read_text())["runs"]
        states = [json.loads(line) for line in recording.read_text().splitlines()]
        taken = [s for s in states[H + 1 :] if s["takeover"]]
        assert abs(len(taken) - (released_at - pressed_at)) <= 2
        assert all(s["command"][0] == 1.0 for s in taken)  # RIGHT: the command's +x
        assert runs["hg-dagger"]["frames"] == 2 * H
        # The live view shows MetaDrive's top-down frame: not blank.
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        from torchrl_upms.human.pygame_window import import_pygame

        pygame = import_pygame()
        image = pygame.surfarray.array3d(pygame.image.load(str(shot)))
        assert image.std() > 10
