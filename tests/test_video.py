"""--video: the learner alone recorded through torchrl's VideoRecorder into a real MP4."""

import numpy as np
import pytest

from torchrl_upms.envs import LaneFollowingEnv
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.record.video import FRAME_HEIGHT, record_evaluation

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")


def read_back(path):
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader]
    return meta, frames


class TestRecordEvaluation:
    @pytest.mark.parametrize("obs, robots", [("camera", 1), ("camera", 4), ("state", 2)])
    def test_an_mp4_of_every_step(self, tmp_path, obs, robots):
        env = LaneFollowingEnv("loop_empty", num_envs=robots, obs=obs, seed=0)
        learner = make_camera_learner() if obs == "camera" else make_state_learner(7)
        path = record_evaluation(learner, env, tmp_path / "eval.mp4", horizon=12)
        meta, frames = read_back(path)
        assert len(frames) == 13  # the reset and 12 steps
        rows = 2 if robots == 4 else 1  # torchrl's grid of the robots
        assert meta["size"][1] == rows * FRAME_HEIGHT and meta["fps"] == 30.0
        assert meta["size"][0] % 2 == 0  # padded to even sizes for H.264
        assert all(f.mean() > 20 for f in frames)  # drawn, not blank

    def test_needs_an_mp4_path(self, tmp_path):
        env = LaneFollowingEnv("loop_empty", num_envs=1, obs="state", seed=0)
        with pytest.raises(ValueError, match=r"\.mp4"):
            record_evaluation(make_state_learner(7), env, tmp_path / "eval.gif", horizon=4)
