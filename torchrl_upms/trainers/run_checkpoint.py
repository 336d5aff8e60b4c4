"""RunCheckpoint: what an interactive training run saves after every episode.

The learner, its optimizer, the random state (:class:`RngStates`), a teacher with state of its
own, the rule's models and the aggregated rows; beside them the algorithm's name and the
metrics rows so far. A resumed run restores all of it, so it loses no aggregated row and
repeats the uninterrupted run's draws.

Where ``torchrl.checkpoint`` (``torchrl/checkpoint/_checkpoint.py``, 0.14.1) is used, and where
not:

- Every stateful part is written and read back by ``StateDictCheckpointAdapter`` with the
  ``"torch"`` payload (``<checkpoint>/<part>/state.pt``, loaded ``weights_only``); its default
  TensorDict payload would memory-map a handful of small tensors per part and episode.
- The aggregated rows go through ``DumpLoadCheckpointAdapter``
  (:meth:`~torchrl_upms.trainers.aggregation.AggregatedDataset.dump` / ``load``: the replay
  buffer's ``dumps`` / ``loads``) into ``<checkpoint>/dataset/``.
- The random state is ``GlobalRNGState`` (Python's, NumPy's, torch's CPU generator and any
  initialised accelerator's), extended by :class:`RngStates` with the start-pose generators
  of the envs this process steps, which torchrl's does not know.
- The directory holding them is not ``Checkpoint``'s nor ``CheckpointRotation``'s but
  :func:`~torchrl_upms.trainers.checkpoint.write_checkpoint`'s (atomic swap keeping the
  previous one, checksums, free-space check, recovery after a crash between the renames;
  why, in :mod:`torchrl_upms.trainers.checkpoint`). The extra values (episode, algorithm,
  metrics rows) are its ``state.pt``. Without ``Checkpoint``, its adapter registry is not
  used either: each part's adapter is named here.

Checkpoints written before the parts had directories of their own (every part in
``state.pt``, torch's generator only) still resume.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torchrl.checkpoint import (
    DumpLoadCheckpointAdapter,
    GlobalRNGState,
    StateDictCheckpointAdapter,
)

from torchrl_upms.contracts import find_start_pose_env
from torchrl_upms.trainers.checkpoint import (
    STATE_FILE,
    checkpoint_to_resume,
    read_checkpoint,
    tensor_bytes,
    write_checkpoint,
)
from torchrl_upms.trainers.run_files import (
    CONFIG_FILE,
    RUN_ID,
    RunMismatchError,
    check_same_run,
    json_run_id,
)

_PARTS = StateDictCheckpointAdapter(payload_format="torch")
_ROWS = DumpLoadCheckpointAdapter()
_ROWS_DIR = "dataset"


def _load(adapter: Any, part: Any, folder: Path) -> None:
    adapter.load(part, folder, map_location=None, tensor_load_kwargs={}, args=(), kwargs={})


class RngStates(GlobalRNGState):
    """The random state a resumed run needs: torchrl's process-global generators and the envs'
    own (:class:`~torchrl_upms.contracts.StartPoseEnv`).

    Args:
        envs: the envs whose start-pose generators are saved.

    Examples:
        >>> import torch
        >>> rngs = RngStates([])
        >>> state = rngs.state_dict()
        >>> first = torch.rand(2)
        >>> rngs.load_state_dict(state)
        >>> torch.equal(torch.rand(2), first)
        True
    """

    def __init__(self, envs: Sequence[Any]) -> None:
        self.envs = list(envs)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "envs": [e.rng_state() for e in self.envs]}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        if "torch" in state_dict:  # written when torch's generator was the only global one
            torch.set_rng_state(state_dict["torch"])
        else:
            super().load_state_dict(state_dict)
        for env, saved in zip(self.envs, state_dict["envs"], strict=True):
            env.set_rng_state(saved)


class RunCheckpoint:
    """Saves and restores the state of one run of an algorithm.

    Args:
        directory: where the checkpoint lives (as ``directory / "checkpoint"``).
        algorithm: the algorithm's name (a checkpoint of another algorithm is refused).
        learner, optimizer: the trained module and its optimizer.
        dataset: the aggregated rows
            (:class:`~torchrl_upms.trainers.aggregation.AggregatedDataset`).
        teacher: saved when it is a module (a teacher with state, e.g. its generator).
        models: the rule's models (:class:`~torchrl_upms.mixing.episode_models.EpisodeModels`),
            saved when there are any.
        envs: the envs whose start-pose generators are saved (None entries are skipped:
            workers keep their own).
        record: the run's :class:`~torchrl_upms.record.episodes.EpisodeRecord`: its row
            count is saved with the episode (then its ``meta.json`` is written), and a load
            rewinds it to that count (the rows of an interrupted episode are written again).

    Examples:
        >>> import tempfile, torch
        >>> from torchrl_upms.trainers.aggregation import AggregatedDataset
        >>> net = torch.nn.Linear(2, 1)
        >>> ckpt = RunCheckpoint(
        ...     tempfile.mkdtemp(), "dagger", learner=net,
        ...     optimizer=torch.optim.SGD(net.parameters(), lr=0.1),
        ...     dataset=AggregatedDataset(["observation"], max_size=8),
        ... )
        >>> _ = ckpt.save(3, [{"episode": 3}])
        >>> ckpt.load()
        (3, [{'episode': 3}])
        >>> sorted(p.name for p in ckpt.path.iterdir())
        ['dataset', 'learner', 'manifest.json', 'optimizer', 'rngs', 'state.pt']
    """

    def __init__(
        self,
        directory: str | Path,
        algorithm: str,
        *,
        learner: torch.nn.Module,
        optimizer: torch.optim.Optimizer,
        dataset: Any,
        teacher: Any = None,
        models: torch.nn.Module | None = None,
        envs: Sequence[Any] = (),
        record: Any = None,
    ) -> None:
        self.algorithm = algorithm
        self.path = Path(directory) / "checkpoint"
        rngs = RngStates([p for p in map(find_start_pose_env, envs) if p is not None])
        self.parts: dict[str, Any] = {"learner": learner, "optimizer": optimizer, "rngs": rngs}
        if isinstance(teacher, torch.nn.Module):
            self.parts["teacher"] = teacher
        if models:
            self.parts["models"] = models
        self.dataset = dataset
        self.record = record
        self.run_id: str | None = None  # the run's (run_binding), saved with every episode

    def exists(self) -> bool:
        """Whether a complete checkpoint is there to resume from."""
        return checkpoint_to_resume(self.path) is not None

    def save(self, episode: int, metrics: list[dict[str, Any]]) -> Path:
        """Writes the state after ``episode`` atomically, with the metrics rows so far."""
        extra = {"episode": episode, "algorithm": self.algorithm, "metrics": metrics}
        extra[RUN_ID] = self.run_id
        if self.record is not None:
            extra["record_rows"] = self.record.rows
        size = self.dataset.nbytes() + sum(
            tensor_bytes(part.state_dict()) for part in self.parts.values()
        )
        path = write_checkpoint(self.path, extra, self._write_parts, dump_bytes=size)
        if self.record is not None:
            self.record.commit(episode)
        return path

    def _write_parts(self, folder: Path) -> None:
        for name, part in self.parts.items():
            _PARTS.save(part, folder / name, args=(), kwargs={})
        _ROWS.save(self.dataset, folder / _ROWS_DIR, args=(), kwargs={})

    def load(self) -> tuple[int, list[dict[str, Any]]]:
        """Restores the last complete checkpoint; ``(the episode it was written after, the
        metrics rows)``.

        Raises:
            FileNotFoundError: there is no checkpoint.
            RunMismatchError: the checkpoint is of another algorithm, of another run than
                ``config.json`` or the record beside it (nothing is restored), or a part's
                state does not fit this run's (the part named).
            CorruptCheckpointError: checkpoints are there but none is intact.
        """
        path = checkpoint_to_resume(self.path)
        if path is None:
            raise FileNotFoundError(f"No checkpoint at {self.path} (nor {self.path}.old).")
        saved = read_checkpoint(path)
        if saved["algorithm"] != self.algorithm:
            raise RunMismatchError(
                f"The checkpoint at {self.path} is of {saved['algorithm']!r}, not "
                f"{self.algorithm!r}."
            )
        ids = {str(path / STATE_FILE): saved.get(RUN_ID)}
        ids[str(self.path.parent / CONFIG_FILE)] = json_run_id(self.path.parent / CONFIG_FILE)
        if self.record is not None:
            ids[str(self.record.path / "meta.json")] = json_run_id(self.record.path / "meta.json")
        check_same_run(ids)
        self.run_id = saved.get(RUN_ID)
        in_state = saved.get("parts", {})  # written before the parts had directories
        for name, part in self.parts.items():
            try:
                if name in in_state:
                    part.load_state_dict(in_state[name])
                elif (path / name).is_dir():
                    _load(_PARTS, part, path / name)
                else:  # a part added since that checkpoint was written
                    warnings.warn(
                        f"{path} holds no {name!r}; it keeps its current state.", stacklevel=2
                    )
            except (RuntimeError, KeyError, ValueError) as err:
                raise RunMismatchError(
                    f"The checkpoint's {name!r} at {path / name} does not fit this run's "
                    f"{name}: {err}"
                ) from err
        _load(_ROWS, self.dataset, path / _ROWS_DIR)
        if self.record is not None:
            if "record_rows" not in saved:  # written without a record: it starts here
                warnings.warn(
                    f"{path} counts no record rows: the record starts anew.", stacklevel=2
                )
            self.record.rewind(int(saved.get("record_rows", 0)))
        return int(saved["episode"]), list(saved["metrics"])
