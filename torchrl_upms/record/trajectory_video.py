"""A recorded trajectory's camera frames as a video: an MP4 (the ``video`` extra, through
:class:`~torchrl_upms.record.video.Mp4Logger`) or a GIF (Pillow, which matplotlib brings;
it shows identical consecutive frames as one, their durations added).

Examples:
    >>> import tempfile, torch
    >>> from tensordict import TensorDict
    >>> pixels = torch.arange(5, dtype=torch.uint8).mul(50).reshape(5, 1, 1, 1).expand(5, 6, 8, 3)
    >>> t = TensorDict({"pixels": pixels[:4], ("next", "pixels"): pixels[1:]}, [4])
    >>> path = write_trajectory_video(t, tempfile.mkdtemp() + "/t.gif", fps=10)
    >>> from PIL import Image
    >>> Image.open(path).n_frames
    5
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import NestedKey, TensorDictBase

from torchrl_upms import keys
from torchrl_upms.record.trajectory_plot import check_trajectory

VIDEO_SUFFIXES = (".mp4", ".gif")


def trajectory_frames(trajectory: TensorDictBase, key: NestedKey = keys.PIXELS) -> torch.Tensor:
    """The ``T + 1`` camera frames of ``trajectory`` (uint8 ``[T + 1, H, W, 3]``): ``key`` on
    every step and, where recorded, ``("next", key)`` after the last.

    Examples:
        >>> from tensordict import TensorDict
        >>> t = TensorDict({"pixels": torch.zeros(4, 6, 8, 3, dtype=torch.uint8),
        ...                 ("next", "pixels"): torch.ones(4, 6, 8, 3, dtype=torch.uint8)}, [4])
        >>> trajectory_frames(t).shape
        torch.Size([5, 6, 8, 3])
        >>> trajectory_frames(t, "observation")
        Traceback (most recent call last):
        ...
        KeyError: "The trajectory has no camera frames: no key 'observation'."
    """
    check_trajectory(trajectory)
    if key not in trajectory.keys(True, True):
        raise KeyError(f"The trajectory has no camera frames: no key {key!r}.")
    frames = trajectory.get(key)
    if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(
            f"{key!r} is no camera image: uint8 [T, H, W, 3] expected, got {frames.dtype} "
            f"{tuple(frames.shape)}."
        )
    following = keys.next_key(key)
    if following in trajectory.keys(True, True):
        frames = torch.cat([frames, trajectory.get(following)[-1:]])
    return frames


def write_trajectory_video(
    trajectory: TensorDictBase,
    path: str | Path,
    *,
    key: NestedKey = keys.PIXELS,
    fps: float = 30.0,
) -> Path:
    """Writes the camera frames of ``trajectory`` (:func:`trajectory_frames`) to ``path``:
    an ``.mp4`` (:class:`~torchrl_upms.record.video.Mp4Logger`) or a ``.gif``; returns it.

    Raises:
        ValueError: another suffix; ``key`` holds no uint8 ``[T, H, W, 3]`` images.
        KeyError: ``key`` is not in ``trajectory``.
        ImportError: ``imageio-ffmpeg`` (MP4) or Pillow (GIF) is not installed.
    """
    path = Path(path)
    if path.suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"The video path must end in one of {VIDEO_SUFFIXES}, got {path}.")
    frames = trajectory_frames(trajectory, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".mp4":
        from torchrl_upms.record.video import Mp4Logger

        Mp4Logger(path.parent, fps=int(fps)).log_video(path.stem, frames.permute(0, 3, 1, 2))
        return path
    from PIL import Image

    images = [Image.fromarray(frame.numpy()) for frame in frames]
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=max(1, round(1000 / fps)), loop=0
    )
    return path
