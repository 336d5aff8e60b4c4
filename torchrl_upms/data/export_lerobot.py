"""A run's episode record as a LeRobotDataset v3.0 directory, written with ``pyarrow``.

The layout follows the v3.0 specification of the lerobot repository (``lerobot`` itself is not
needed): ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet``,
``meta/episodes/chunk-000/file-000.parquet``, ``data/chunk-000/file-000.parquet`` and, for
image observations, ``videos/observation.images.<camera>/chunk-000/file-000.mp4`` (H.264 by
imageio-ffmpeg, every episode back to back). One LeRobot episode per trajectory of the record
(:meth:`~torchrl_upms.data.record.Record.trajectories`: one env's steps of one protocol
episode, split after done steps). Frames:

- ``observation.state`` (the ``"observation"`` vector, where the env has one) and
  ``observation.images.<camera>`` (a video, for every uint8 ``[H, W, 3]`` observation; the
  camera is named after the key, e.g. ``pixels``);
- ``action``: the executed action; ``intervention`` (bool): the teacher was in control
  (``("mix", "source") == 0``), as LeRobot's DAgger rollouts mark it; ``next.reward``,
  ``next.done``, ``next.truncated``;
- ``complementary_info.*``: ``is_intervention`` (HIL-SERL's name), ``label`` (the aggregated
  label, zeros where the row got none) and ``aggregated``, ``teacher_action``,
  ``learner_action``, ``u_teacher``, ``u_learner``, ``p_teacher``, ``source`` (0 teacher,
  1 learner, 2 explorer), ``queried``, ``terminated``, ``penalty``, ``out_of_bounds``,
  ``env``, ``episode`` (the protocol episode), ``step`` and ``learner_version``, where the
  record has them, and ``record_row`` (the row's place in the record: the order the run
  collected and aggregated its rows in);
- LeRobot's own ``timestamp``, ``frame_index``, ``episode_index``, ``index``, ``task_index``.

``meta/iil.json`` holds what LeRobot's ``info.json`` has no place for (it drops unknown keys):
the algorithm, the seed, the source codes, and each LeRobot episode's env, protocol episode
and learner version.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.data.record import Record

DEFAULT_FPS = 30.0
CHUNK = "chunk-000/file-000"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
# (LeRobot feature name, record key); complementary_info.* where the record has the key.
FRAME_KEYS = [
    ("action", keys.ACTION),
    ("next.reward", keys.next_key(keys.REWARD)),
    ("next.done", keys.next_key(keys.DONE)),
    ("next.truncated", keys.next_key(keys.TRUNCATED)),
]
INFO_KEYS = [
    ("label", keys.LABEL),
    ("aggregated", keys.RECORD_AGGREGATED),
    ("teacher_action", keys.TEACHER_ACTION),
    ("learner_action", keys.LEARNER_ACTION),
    ("u_teacher", keys.TEACHER_UNCERTAINTY),
    ("u_learner", keys.LEARNER_UNCERTAINTY),
    ("p_teacher", keys.MIX_P_TEACHER),
    ("source", keys.MIX_SOURCE),
    ("queried", keys.TEACHER_QUERIED),
    ("terminated", keys.next_key(keys.TERMINATED)),
    ("penalty", keys.next_key(keys.PENALTY)),
    ("out_of_bounds", keys.next_key(keys.OUT_OF_BOUNDS)),
    ("env", keys.RECORD_ENV),
    ("episode", keys.RECORD_EPISODE),
    ("step", keys.RECORD_STEP),
    ("learner_version", keys.RECORD_LEARNER_VERSION),
]


def image_keys(record: Record) -> list[tuple[str, ...]]:
    """The record's image observations (uint8 ``[H, W, 3]``)."""
    steps = record.steps()
    return [
        k
        for k in record.observation_keys
        if steps.get(k).dtype == torch.uint8 and steps.get(k).ndim == 4
    ]


def _dtype(array: np.ndarray) -> str:
    return "bool" if array.dtype == np.bool_ else str(array.dtype)


def _column(array: np.ndarray):
    import pyarrow as pa

    if array.ndim == 1:
        return pa.array(array)
    width = int(np.prod(array.shape[1:]))
    return pa.FixedSizeListArray.from_arrays(pa.array(array.reshape(-1)), width)


def _stats(array: np.ndarray) -> dict[str, Any]:
    values = array.astype(np.float64).reshape(array.shape[0], -1)
    finite = np.where(np.isfinite(values), values, np.nan)
    out = {
        "min": np.nanmin(finite, 0),
        "max": np.nanmax(finite, 0),
        "mean": np.nanmean(finite, 0),
        "std": np.nanstd(finite, 0),
    }
    out = {k: np.nan_to_num(v).tolist() for k, v in out.items()}
    return {**out, "count": [int(array.shape[0])]}


def _frames(steps: TensorDictBase, fps: float, lengths: list[int]) -> dict[str, np.ndarray]:
    """The frame columns (features' arrays) of the ordered steps."""
    have = set(steps.keys(True, True))
    cols: dict[str, np.ndarray] = {}
    if keys.OBSERVATION in have:
        cols["observation.state"] = steps.get(keys.OBSERVATION).float().numpy()
    for name, key in FRAME_KEYS:
        if key in have:
            cols[name] = steps.get(key).numpy()
    source = steps.get(keys.MIX_SOURCE).reshape(-1).numpy()
    cols["intervention"] = source == keys.SOURCE_TEACHER
    cols["complementary_info.is_intervention"] = cols["intervention"].copy()
    for name, key in INFO_KEYS:
        if key in have:
            cols[f"complementary_info.{name}"] = steps.get(key).numpy()
    cols = {k: (v.reshape(-1) if v.ndim == 2 and v.shape[1] == 1 else v) for k, v in cols.items()}
    frame = np.concatenate([np.arange(n) for n in lengths])
    episode = np.repeat(np.arange(len(lengths)), lengths)
    cols["timestamp"] = (frame / fps).astype(np.float32)
    cols["frame_index"] = frame.astype(np.int64)
    cols["episode_index"] = episode.astype(np.int64)
    cols["index"] = np.arange(len(frame), dtype=np.int64)
    cols["task_index"] = np.zeros(len(frame), dtype=np.int64)
    return cols


def _write_video(frames: torch.Tensor, path: Path, fps: float) -> dict[str, Any]:
    import imageio_ffmpeg

    path.parent.mkdir(parents=True, exist_ok=True)
    n, height, width, _ = frames.shape
    writer = imageio_ffmpeg.write_frames(
        str(path),
        (width, height),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        quality=None,
        output_params=["-crf", "12", "-g", "1"],
        macro_block_size=1,
    )  # every frame a key frame: exact seeks
    writer.send(None)
    for start in range(0, n, 256):
        writer.send(np.ascontiguousarray(frames[start : start + 256].numpy()))
    writer.close()
    return {
        "video.height": height,
        "video.width": width,
        "video.codec": "h264",
        "video.pix_fmt": "yuv420p",
        "video.is_depth_map": False,
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": False,
    }


def write_lerobot(record: Record, out: Path, *, fps: float | None = None, task: str = "") -> int:
    """Writes ``record`` as a LeRobotDataset v3.0 into the (empty) directory ``out``;
    returns the number of frames."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fps = float(fps or record.meta.get("fps") or DEFAULT_FPS)
    task = task or f"{record.meta.get('algorithm', 'interactive')} run"
    parts = record.trajectory_indices()
    if not parts:
        raise ValueError(f"The record at {record.path} has no complete episode to export.")
    order = torch.cat(parts)
    lengths = [len(p) for p in parts]
    steps = record.steps()[order]
    cols = _frames(steps, fps, lengths)
    cols["complementary_info.record_row"] = order.numpy().astype(np.int64)  # the write order
    features: dict[str, Any] = {}
    for name, array in cols.items():
        shape = list(array.shape[1:]) or [1]
        features[name] = {"dtype": _dtype(array), "shape": shape, "names": None}
    stats = {k: _stats(v) for k, v in cols.items() if k not in ("index",)}
    ends = np.cumsum(lengths)
    episodes: dict[str, Any] = {
        "episode_index": list(range(len(lengths))),
        "tasks": [[task]] * len(lengths),
        "length": lengths,
        "data/chunk_index": [0] * len(lengths),
        "data/file_index": [0] * len(lengths),
        "dataset_from_index": (ends - lengths).tolist(),
        "dataset_to_index": ends.tolist(),
        "meta/episodes/chunk_index": [0] * len(lengths),
        "meta/episodes/file_index": [0] * len(lengths),
    }
    for key in image_keys(record):
        name = "observation.images." + "_".join(key)
        pixels = steps.get(key)
        info = _write_video(
            pixels, out / VIDEO_PATH.format(video_key=name, chunk_index=0, file_index=0), fps
        )
        shape = list(pixels.shape[1:])
        features[name] = {
            "dtype": "video",
            "shape": shape,
            "names": ["height", "width", "channels"],
            "info": info,
        }
        scaled = pixels.float().div(255).permute(0, 3, 1, 2)  # LeRobot's (c, 1, 1) stats
        stats[name] = {
            "min": scaled.amin((0, 2, 3)).reshape(3, 1, 1).tolist(),
            "max": scaled.amax((0, 2, 3)).reshape(3, 1, 1).tolist(),
            "mean": scaled.mean((0, 2, 3)).reshape(3, 1, 1).tolist(),
            "std": scaled.std((0, 2, 3)).reshape(3, 1, 1).tolist(),
            "count": [len(order)],
        }
        episodes[f"videos/{name}/chunk_index"] = [0] * len(lengths)
        episodes[f"videos/{name}/file_index"] = [0] * len(lengths)
        episodes[f"videos/{name}/from_timestamp"] = ((ends - lengths) / fps).tolist()
        episodes[f"videos/{name}/to_timestamp"] = (ends / fps).tolist()
    (out / "data/chunk-000").mkdir(parents=True)
    table = pa.table({k: _column(v) for k, v in cols.items()})
    pq.write_table(table, out / DATA_PATH.format(chunk_index=0, file_index=0))
    (out / "meta/episodes/chunk-000").mkdir(parents=True)
    pq.write_table(pa.table(episodes), out / f"meta/episodes/{CHUNK}.parquet")
    import pandas as pd  # (with datasets) the task string is the table's index, as LeRobot's

    tasks = pd.DataFrame({"task_index": [0]}, index=pd.Index([task], name="task"))
    tasks.to_parquet(out / "meta/tasks.parquet")
    n = len(order)
    info = {
        "codebase_version": "v3.0",
        "robot_type": "torchrl_upms",
        "total_episodes": len(lengths),
        "total_frames": n,
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": f"0:{len(lengths)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if image_keys(record) else None,
        "features": features,
    }
    (out / "meta/info.json").write_text(json.dumps(info, indent=4))
    (out / "meta/stats.json").write_text(json.dumps(stats, indent=4))
    (out / "meta/iil.json").write_text(json.dumps(iil_sidecar(record, steps, lengths), indent=1))
    return n


def iil_sidecar(record: Record, steps: TensorDictBase, lengths: list[int]) -> dict[str, Any]:
    """What ``info.json`` has no place for: the run and each episode's origin."""
    first = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)
    origin = {
        name: steps.get(key).reshape(-1)[torch.as_tensor(first)].tolist()
        for name, key in (
            ("env", keys.RECORD_ENV),
            ("episode", keys.RECORD_EPISODE),
            ("learner_version", keys.RECORD_LEARNER_VERSION),
        )
    }
    run = {k: record.meta.get(k) for k in ("algorithm", "seed", "horizon", "fps")}
    return {
        "format": "torchrl_upms interactive imitation learning",
        "run": run,
        "source_codes": {"0": "teacher", "1": "learner", "2": "explorer"},
        "intervention": "the teacher was in control of the step (source == 0)",
        "label": "the action the learner was trained to imitate on that row (zeros: none)",
        "episodes": [
            dict(zip(origin, values, strict=True)) for values in zip(*origin.values(), strict=True)
        ],
    }
