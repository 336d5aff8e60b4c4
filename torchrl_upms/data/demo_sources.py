"""The frames of a demonstration source, read the same way from every format.

:func:`read_frames` opens a run's episode record, a LeRobot v3.0 directory or a Minari
dataset and returns its frames in one shape: a dict of tensors ``[N, ...]`` with the asked
observation keys (under ``("obs", key)``), ``"action"`` (the executed action), ``"episode"``
(the source's episode: the protocol episode of this library's records and exports, else
LeRobot's ``episode_index`` or the Minari episode id) and ``"order"`` (the frames' order: the
record's row, which this library's exports keep as ``record_row``, else the frame index), and,
where the source has them, ``"intervention"`` (the teacher was in control), ``"queried"`` and
``"teacher_action"`` (the teacher gave its action), ``"aggregated"`` and ``"label"`` (the
source run's training rows).

A learner's observation key names a LeRobot feature as this library's export writes it:
``"observation"`` is ``observation.state``; any other key ``k`` is ``observation.images.<k>``
(a video, decoded) or ``observation.<k>``, nested keys joined by ``_``. In Minari, ``k`` is
the observation (one space) or its entry ``k`` (a ``Dict`` space). ``key_map`` names another
feature or entry for a key.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import NestedKey

from torchrl_upms import keys
from torchrl_upms.data.record import load_record, record_dir
from torchrl_upms.data.run_check import check_run
from torchrl_upms.record.episodes import META

SOURCE_FORMATS = ("record", "lerobot", "minari")
Frames = dict[Any, torch.Tensor]


def as_float_unless_integer(values: torch.Tensor) -> torch.Tensor:
    """Float values as float32; integer ones (a discrete action) as they are."""
    return values.float() if values.is_floating_point() else values


def _name(key: NestedKey) -> str:
    return key if isinstance(key, str) else "_".join(key)


def source_format(path: Path) -> str:
    """``"record"``, ``"lerobot"`` or ``"minari"``: what ``path`` holds."""
    if (record_dir(path) / META).is_file():
        return "record"
    if (path / "meta" / "info.json").is_file():
        return "lerobot"
    if minari_data_dirs(path):
        return "minari"
    raise FileNotFoundError(
        f"No demonstrations at {path}: expected a run's episode record (record/{META}), a "
        "LeRobot v3.0 directory (meta/info.json) or a Minari dataset (data/metadata.json)."
    )


def minari_data_dirs(path: Path) -> list[Path]:
    """The Minari datasets' ``data`` folders at or under ``path``."""
    if not path.is_dir():
        return []
    return sorted(p.parent for p in path.glob("**/data/metadata.json"))


def read_frames(
    path: str | Path, obs_keys: Sequence[NestedKey], key_map: Mapping | None = None
) -> tuple[str, Frames]:
    """``(format, frames)`` of the source at ``path`` (see the module's docs)."""
    path = Path(path)
    kind = source_format(path)
    reader = {"record": _record, "lerobot": _lerobot, "minari": _minari}[kind]
    return kind, reader(path, list(obs_keys), dict(key_map or {}))


def _record(path: Path, obs_keys: list, key_map: dict) -> Frames:
    record = load_record(path)  # its checksums
    check_run(record)  # in a run's folder: the run's, its counts the run's own
    if len(record) == 0:
        raise ValueError(f"The record at {record.path} holds no row (no episode committed).")
    steps = record.steps()
    have = set(steps.keys(True, True))
    frames: Frames = {}
    for key in obs_keys:
        stored = key_map.get(key, key)
        if stored not in have:
            raise KeyError(
                f"The record at {record.path} has no observation {stored!r} (the learner reads "
                f"{key!r}); it holds {record.observation_keys}."
            )
        frames["obs", key] = steps.get(stored).clone()
    frames["action"] = steps.get(keys.ACTION).clone()
    frames["intervention"] = steps.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER
    optional = {
        "queried": keys.TEACHER_QUERIED,
        "teacher_action": keys.TEACHER_ACTION,
        "label": keys.LABEL,
        "aggregated": keys.RECORD_AGGREGATED,
    }
    for name, key in optional.items():
        if key in have:
            frames[name] = steps.get(key).clone()
    frames["episode"] = steps.get(keys.RECORD_EPISODE).reshape(-1).long()
    frames["order"] = torch.arange(len(record))
    return frames


# ----------------------------------------------------------------------------- LeRobot
LEROBOT_COLUMNS = {  # our name -> the LeRobot columns that may hold it, in order of preference
    "intervention": ("intervention", "complementary_info.is_intervention"),
    "queried": ("complementary_info.queried",),
    "teacher_action": ("complementary_info.teacher_action",),
    "label": ("complementary_info.label",),
    "aggregated": ("complementary_info.aggregated",),
    "episode": ("complementary_info.episode", "episode_index"),
    "order": ("complementary_info.record_row", "index"),
}


def _column(table, name: str, shape: list[int]) -> torch.Tensor:
    column = table.column(name).combine_chunks()
    values = column.flatten() if hasattr(column, "flatten") else column
    array = np.asarray(values.to_numpy(zero_copy_only=False))
    return torch.from_numpy(array.reshape(len(table), *shape).copy())


def _feature(features: dict, key: NestedKey, key_map: dict, path: Path) -> str:
    if key in key_map:
        candidates = [key_map[key]]
    elif key == keys.OBSERVATION:
        candidates = ["observation.state"]
    else:
        candidates = [f"observation.images.{_name(key)}", f"observation.{_name(key)}"]
    for name in candidates:
        if name in features:
            return name
    raise KeyError(
        f"The LeRobot dataset at {path} has no feature for the learner's {key!r} (looked for "
        f"{candidates}; give key_map={{{key!r}: feature}}); its observation features: "
        f"{sorted(f for f in features if f.startswith('observation'))}."
    )


def _lerobot(path: Path, obs_keys: list, key_map: dict) -> Frames:
    import pyarrow as pa
    import pyarrow.parquet as pq

    info = json.loads((path / "meta" / "info.json").read_text())
    features = info["features"]
    files = sorted((path / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise FileNotFoundError(f"The LeRobot dataset at {path} has no data/*/*.parquet file.")
    table = pa.concat_tables([pq.read_table(f) for f in files])
    table = table.sort_by("index")
    if len(table) == 0:
        raise ValueError(f"The LeRobot dataset at {path} holds no frame (an empty dataset).")
    frames: Frames = {}
    for key in obs_keys:
        name = _feature(features, key, key_map, path)
        feature = features[name]
        if feature["dtype"] == "video":
            frames["obs", key] = _video_frames(path, info, name, table)
        elif feature["dtype"] == "image":
            raise ValueError(
                f"The LeRobot feature {name!r} at {path} is stored as images; numeric features "
                "and videos are read."
            )
        else:
            frames["obs", key] = _column(table, name, feature["shape"])
    frames["action"] = as_float_unless_integer(
        _column(table, "action", features["action"]["shape"])
    )
    for ours, columns in LEROBOT_COLUMNS.items():
        for name in columns:
            if name in table.column_names:
                shape = features.get(name, {}).get("shape", [1])
                value = _column(table, name, shape)
                frames[ours] = value.reshape(len(table)) if shape == [1] else value
                break
    frames["episode"], frames["order"] = frames["episode"].long(), frames["order"].long()
    return frames


def _video_frames(path: Path, info: dict, name: str, table) -> torch.Tensor:
    """The decoded frames of the video feature ``name`` for every row of ``table``."""
    import imageio_ffmpeg
    import pyarrow.parquet as pq

    episodes = pq.read_table(sorted((path / "meta" / "episodes").glob("chunk-*/file-*.parquet")))
    episodes = {k: episodes.column(k).to_pylist() for k in episodes.column_names}
    fps, decoded = float(info["fps"]), {}
    start: dict[int, tuple[tuple[int, int], int]] = {}
    for i, episode in enumerate(episodes["episode_index"]):
        column = f"videos/{name}/"
        where = (episodes[column + "chunk_index"][i], episodes[column + "file_index"][i])
        start[episode] = (where, round(episodes[column + "from_timestamp"][i] * fps))
    for chunk, file in {w for w, _ in start.values()}:
        video = path / info["video_path"].format(video_key=name, chunk_index=chunk, file_index=file)
        reader = imageio_ffmpeg.read_frames(str(video))
        width, height = next(reader)["size"]
        decoded[chunk, file] = np.stack(
            [np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader]
        )
    episode = table.column("episode_index").to_numpy()
    frame = table.column("frame_index").to_numpy()
    out = np.stack(
        [decoded[start[e][0]][start[e][1] + f] for e, f in zip(episode, frame, strict=True)]
    )
    return torch.from_numpy(out)


# ------------------------------------------------------------------------------ Minari
MINARI_INFOS = (
    "intervention",
    "queried",
    "teacher_action",
    "label",
    "aggregated",
    "episode",
    "record_row",
)


def _minari(path: Path, obs_keys: list, key_map: dict) -> Frames:
    from minari import MinariDataset

    found = minari_data_dirs(path)
    if len(found) != 1:
        raise ValueError(
            f"{path} holds {len(found)} Minari datasets ({[str(p) for p in found]}); name one."
        )
    dataset = MinariDataset(found[0])
    parts: dict[Any, list] = {}
    offset = 0
    for episode in dataset.iterate_episodes():
        size = len(episode.actions)
        obs = episode.observations
        for key in obs_keys:
            name = key_map.get(key, _name(key))
            if isinstance(obs, dict):
                if name not in obs:
                    raise KeyError(
                        f"The Minari dataset at {found[0]} has no observation {name!r} (the "
                        f"learner reads {key!r}); it holds {sorted(obs)}."
                    )
                value = obs[name]
            elif len(obs_keys) == 1:
                value = obs
            else:
                raise ValueError(
                    f"The Minari dataset at {found[0]} has one observation space; the learner "
                    f"reads {obs_keys}."
                )
            parts.setdefault(("obs", key), []).append(torch.as_tensor(np.asarray(value)[:size]))
        parts.setdefault("action", []).append(torch.as_tensor(np.asarray(episode.actions)))
        infos = episode.infos or {}
        for name in MINARI_INFOS:
            if name in infos:
                ours = "order" if name == "record_row" else name
                parts.setdefault(ours, []).append(torch.as_tensor(np.asarray(infos[name])[1:]))
        if "episode" not in infos:
            parts.setdefault("episode", []).append(torch.full((size,), int(episode.id)))
        if "record_row" not in infos:
            parts.setdefault("order", []).append(torch.arange(offset, offset + size))
        offset += size
    if not parts:
        raise ValueError(f"The Minari dataset at {found[0]} has no episode.")
    frames = {k: torch.cat(v) for k, v in parts.items()}
    frames["action"] = as_float_unless_integer(frames["action"])
    frames["episode"], frames["order"] = frames["episode"].long(), frames["order"].long()
    return frames
