"""RunCheckpoint: what an interactive training run saves after every episode.

One :class:`~torchrl_upms.trainers.checkpoint.Checkpointer` over the run's state: the learner, its
optimizer, the random state (torch's and the start-pose generators of the envs this process
steps), a teacher with state of its own, the rule's models, and the aggregated rows; beside
them the algorithm's name and the metrics rows so far. A resumed run restores all of it, so it
loses no aggregated row and repeats the uninterrupted run's draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from torchrl_upms.contracts import find_start_pose_env
from torchrl_upms.trainers.checkpoint import Checkpointer, RngStates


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
    ) -> None:
        self.algorithm = algorithm
        rngs = RngStates([p for p in map(find_start_pose_env, envs) if p is not None])
        parts = {"learner": learner, "optimizer": optimizer, "rngs": rngs}
        if isinstance(teacher, torch.nn.Module):
            parts["teacher"] = teacher
        if models:
            parts["models"] = models
        path = Path(directory) / "checkpoint"
        self.checkpointer = Checkpointer(path, parts, {"dataset": dataset})

    @property
    def path(self) -> Path:
        return self.checkpointer.path

    def exists(self) -> bool:
        """Whether a complete checkpoint is there to resume from."""
        return self.checkpointer.exists()

    def save(self, episode: int, metrics: list[dict[str, Any]]) -> Path:
        """Writes the state after ``episode`` atomically, with the metrics rows so far."""
        return self.checkpointer.save(episode=episode, algorithm=self.algorithm, metrics=metrics)

    def load(self) -> tuple[int, list[dict[str, Any]]]:
        """Restores the last complete checkpoint; ``(the episode it was written after, the
        metrics rows)``.

        Raises:
            ValueError: the checkpoint is of another algorithm (nothing is restored).
        """
        saved = self.checkpointer.peek()
        if saved["algorithm"] != self.algorithm:
            raise ValueError(
                f"The checkpoint at {self.path} is of {saved['algorithm']!r}, not "
                f"{self.algorithm!r}."
            )
        return int(saved["episode"]), list(self.checkpointer.load()["metrics"])
