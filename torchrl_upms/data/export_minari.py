"""A run's episode record as a Minari dataset, through Minari's own API.

One Minari episode per trajectory of the record (one env's steps of one protocol episode,
split after done steps): ``T + 1`` observations (the recorded next observation ends it),
``T`` executed actions (a discrete action as gymnasium's ``Discrete(n)`` index, whatever the
env's TorchRL encoding; the LeRobot export keeps that encoding), rewards, terminations
(``("next", "terminated")``) and truncations
(``("next", "truncated")``, and the last step of a trajectory that ended with its protocol
episode). The observations are ``"observation"`` and every image observation (a ``Dict``
space when there are several, the images stored exactly: no JPEG). ``infos`` follow
gymnasium: entry ``t + 1`` is about step ``t`` (entry 0, the reset's, is zeros):
``intervention``, ``teacher_action``, ``learner_action``, ``u_teacher``, ``u_learner``,
``p_teacher``, ``source``, ``queried``, ``label``, ``aggregated``, ``env``, ``episode``,
``step``, ``learner_version``, ``penalty``, ``out_of_bounds``, where the record has them, and
``record_row`` (the row's place in the record: the order the run collected it in).

The export's directory is a Minari datasets root: load with ``MINARI_DATASETS_PATH`` set to
it, e.g. ``minari.load_dataset(dataset_id)``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.data.export_lerobot import INFO_KEYS, image_keys
from torchrl_upms.data.record import Record
from torchrl_upms.modules.discrete_actions import DiscreteActions, spec_from_json


@contextlib.contextmanager
def datasets_path(path: Path) -> Iterator[None]:
    """``MINARI_DATASETS_PATH`` set to ``path`` inside the block."""
    before = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(path).resolve())  # minari needs it absolute
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = before


def default_dataset_id(record: Record) -> str:
    """``torchrl_upms/<algorithm>/seed<seed>-v0``."""
    return f"torchrl_upms/{record.meta.get('algorithm', 'run')}/seed{record.meta.get('seed', 0)}-v0"


def _space(values: torch.Tensor):
    from gymnasium import spaces

    shape = tuple(values.shape[1:])
    if values.dtype == torch.uint8:
        return spaces.Box(0, 255, shape, np.uint8)
    return spaces.Box(-np.inf, np.inf, shape, np.float32)


def action_space_and_values(record: Record, steps: TensorDictBase):
    """The dataset's action space and a function giving a trajectory's actions in it: a
    discrete action spec (the record's ``action_spec``) as gymnasium's ``Discrete(n)`` with
    index actions (a one-hot action turned into its index), else a float ``Box``."""
    from gymnasium import spaces

    discrete = spec_from_json(record.meta.get("action_spec"))
    if discrete is None:
        return _space(steps.get(keys.ACTION)), lambda traj: traj.get(keys.ACTION).numpy()
    actions = DiscreteActions(discrete)

    def values(traj: TensorDictBase) -> np.ndarray:
        return actions.index(traj.get(keys.ACTION), batch_ndim=1).numpy()

    return spaces.Discrete(actions.n), values


def observation_keys(record: Record) -> list[tuple[str, ...]]:
    """The exported observations: ``"observation"`` (where there is one) and the images."""
    obs = [k for k in record.observation_keys if k == (keys.OBSERVATION,)]
    return obs + image_keys(record)


def write_minari(record: Record, out: Path, *, dataset_id: str | None = None) -> int:
    """Writes ``record`` as the Minari dataset ``dataset_id`` under the datasets root
    ``out``; returns the number of steps."""
    import minari
    from gymnasium import spaces
    from minari.data_collector.episode_buffer import EpisodeBuffer

    dataset_id = dataset_id or default_dataset_id(record)
    obs_keys = observation_keys(record)
    if not obs_keys:
        raise ValueError(f"The record at {record.path} has no observation to export.")
    names = ["_".join(k) for k in obs_keys]
    steps = record.steps()
    have = set(steps.keys(True, True))
    buffers, total = [], 0
    action_space, actions = action_space_and_values(record, steps)
    for i, index in enumerate(record.trajectory_indices()):
        traj = record.trajectory(index)
        obs = {
            n: np.concatenate([traj.get(k).numpy(), traj.get(("next", *k))[-1:].numpy()])
            for n, k in zip(names, obs_keys, strict=True)
        }
        size = len(traj)
        flag = {
            k: traj.get(keys.next_key(k)).reshape(-1).numpy().astype(bool)
            for k in (keys.TERMINATED, keys.TRUNCATED)
            if keys.next_key(k) in have
        }
        terminated = flag.get(keys.TERMINATED, np.zeros(size, bool))
        truncated = flag.get(keys.TRUNCATED, np.zeros(size, bool)).copy()
        truncated[-1] |= not terminated[-1]
        infos = {"intervention": traj.get(keys.MIX_SOURCE).reshape(-1) == keys.SOURCE_TEACHER}
        for name, key in INFO_KEYS:
            if key in have:
                infos[name] = traj.get(key)
        infos["record_row"] = index  # the row's place in the record (the write order)
        infos = {n: _with_reset(v.numpy()) for n, v in infos.items()}
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=obs[names[0]] if len(names) == 1 else obs,
                actions=actions(traj),
                rewards=traj.get(keys.next_key(keys.REWARD)).reshape(-1).numpy(),
                terminations=terminated,
                truncations=truncated,
                infos=infos,
            )
        )
        total += size
    if not buffers:
        raise ValueError(f"The record at {record.path} has no complete episode to export.")
    spaces_ = {n: _space(steps.get(k)) for n, k in zip(names, obs_keys, strict=True)}
    observation_space = spaces_[names[0]] if len(names) == 1 else spaces.Dict(spaces_)
    with datasets_path(out):
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            observation_space=observation_space,
            action_space=action_space,
            data_format="hdf5",
            algorithm_name=str(record.meta.get("algorithm")),
            jpeg_encoding=False,
            description="Every step of an interactive imitation learning run (torchrl_upms).",
        )
    return total


def _with_reset(values: np.ndarray) -> np.ndarray:
    """``values`` ``[T, ...]`` after a zero row (the reset's info): ``[T + 1, ...]``."""
    if values.ndim == 2 and values.shape[1] == 1:
        values = values.reshape(-1)
    return np.concatenate([np.zeros_like(values[:1]), values])
