"""The run's settings in two dataclasses, shared by the trainer, the collector and the examples.

:class:`TrainerConfig` holds the protocol (episodes, horizon, training phase, seeds,
evaluation, checkpoints); :class:`BackendConfig` where the envs run. Each field's ``help`` is
its documentation and the command line's ``--flag`` text
(:func:`torchrl_upms.cli.flags.add_flags`): one place per default.

Examples:
    >>> config = TrainerConfig(episodes=3)
    >>> config.episodes, config.horizon
    (3, 512)
    >>> TrainerConfig(horizon=0)
    Traceback (most recent call last):
    ...
    ValueError: TrainerConfig.horizon must be >= 1, got 0.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from torchrl_upms.checks import check_bool, check_choice, check_instance, check_int

BACKENDS = ("direct", "process", "ray")
# torchrl's loggers (torchrl_upms.record.loggers)
LOGGERS = ("csv", "tensorboard", "wandb", "mlflow")
STORAGES = ("memory", "memmap")
FIT_RNGS = ("global", "episode")
REFITS = ("warm", "scratch")
RESET_SEEDS = ("episode", "run")
MAX_FRAMES_PER_BATCH = 16384
EVAL_SEED_OFFSET = 100_000  # held-out evaluation starts: far from the training seeds


def _flag(default, help: str, **extra) -> Any:
    return field(default=default, metadata={"help": help, **extra})


def _int_field(config, name: str, low: int | None, optional: bool = False) -> None:
    check_int(f"{type(config).__name__}.{name}", getattr(config, name), low, optional=optional)


@dataclass
class TrainerConfig:
    """The interactive protocol (the paper's Alg. 3) and its bookkeeping."""

    episodes: int = _flag(10, "episodes of the protocol (episode 0: the teacher alone)")
    horizon: int = _flag(512, "steps per episode")
    epochs: int = _flag(10, "training epochs over the aggregated data after each episode")
    batch_size: int = _flag(32, "minibatch size of the training phase")
    seed: int = _flag(0, "seeds torch, the env made from a factory and the dataset shuffle")
    start_pose_seed: int = _flag(1234, "episode i starts at poses drawn with this seed + i")
    reset_seeds: str = _flag(
        "episode",
        "an env without start poses (a gymnasium env): 'episode' seeds its reset before episode "
        "i with start_pose_seed + i (the same starts for every algorithm), 'run' seeds it once "
        "with seed and lets its own generator go on (how runs were made before this option)",
        choices=RESET_SEEDS,
    )
    eval_horizon: int | None = _flag(None, "steps of each evaluation (default: horizon)")
    eval_every: int = _flag(1, "evaluate after every N-th episode and after the last one")
    fit_rng: str = _flag(
        "global",
        "the training phase's random numbers (dropout): 'global' (torch's, where the "
        "collection left them) or 'episode' (seeded from seed and episode: a fit depends only "
        "on its data)",
        choices=FIT_RNGS,
    )
    teacher_episodes: int = _flag(
        1,
        "the first N episodes the teacher alone acts and labels (the warm start, inside the "
        "run's episodes; 1: the paper's episode 0)",
    )
    fit_every: int = _flag(
        1,
        "train the learner after the warm start's last episode, then after every N-th episode "
        "(a round of N episodes) and after the last one; 1: after every episode",
    )
    refit: str = _flag(
        "warm",
        "each training phase starts from the learner as it is ('warm') or from freshly "
        "initialised weights and a cleared optimizer state ('scratch', HG-DAgger's reference)",
        choices=REFITS,
    )
    skip_first_episode: bool = _flag(
        False, "with demonstrations: they stand in for episode 0, which is not collected"
    )
    storage: str = _flag("memory", "aggregated rows in 'memory' or on disk ('memmap')")
    checkpoint_dir: str | None = _flag(None, "write a checkpoint there after every episode")
    record: bool = _flag(
        True, "with checkpoint_dir: record every collected step in CHECKPOINT_DIR/record"
    )
    log_dir: str = _flag("runs", "where the logger writes")
    logger: str = _flag(
        "csv",
        "the logger: csv, tensorboard, wandb (offline) or mlflow (each but csv: its extra)",
        choices=LOGGERS,
    )
    progress: bool = _flag(True, "show a progress bar (tqdm)", flag=False)
    threads: int | None = _flag(
        1,
        "torch threads while the run trains, one by default: on 2 cores a second thread makes "
        "the main job 1.18x faster alone and 2.2x slower beside one busy process "
        "(benchmarks/results/speed.md, 'Threads'); None, in Python: torch's own setting",
    )

    def __post_init__(self) -> None:
        for name, low in [("episodes", 1), ("horizon", 1), ("epochs", 0), ("batch_size", 1)]:
            _int_field(self, name, low)
        _int_field(self, "eval_every", 1)
        _int_field(self, "teacher_episodes", 1)
        _int_field(self, "fit_every", 1)
        _int_field(self, "threads", 1, optional=True)
        check_choice("TrainerConfig.refit", self.refit, REFITS)
        _int_field(self, "eval_horizon", 1, optional=True)
        _int_field(self, "seed", None)  # before any folder is made (torch.manual_seed reads it)
        _int_field(self, "start_pose_seed", None)
        check_choice("TrainerConfig.logger", self.logger, LOGGERS)
        check_choice("TrainerConfig.storage", self.storage, STORAGES)
        check_choice("TrainerConfig.fit_rng", self.fit_rng, FIT_RNGS)
        check_choice("TrainerConfig.reset_seeds", self.reset_seeds, RESET_SEEDS)
        check_bool("TrainerConfig.skip_first_episode", self.skip_first_episode)
        folder = (str, os.PathLike)
        check_instance("TrainerConfig.checkpoint_dir", self.checkpoint_dir, folder, optional=True)
        check_instance("TrainerConfig.log_dir", self.log_dir, folder)
        check_bool("TrainerConfig.progress", self.progress)
        check_bool("TrainerConfig.record", self.record)

    def check_demonstrations(self, given: bool) -> None:
        """``skip_first_episode`` needs demonstrations (``given``) to stand in for episode 0:
        a ``ValueError`` otherwise (the spec and the trainer's parts check it alike)."""
        if self.skip_first_episode and not given:
            raise ValueError(
                "TrainerConfig.skip_first_episode needs demonstrations to stand in for episode 0."
            )

    def fit_due(self, episode: int) -> bool:
        """Whether the learner trains after ``episode``: after the warm start's last episode
        (``teacher_episodes - 1``), then after every ``fit_every``-th episode and after the
        last one (every episode by default).

        Examples:
            >>> config = TrainerConfig(episodes=10, teacher_episodes=3, fit_every=2)
            >>> [e for e in range(10) if config.fit_due(e)]
            [2, 4, 6, 8, 9]
        """
        since = episode - (self.teacher_episodes - 1)
        return episode == self.episodes - 1 or (since >= 0 and since % self.fit_every == 0)

    def fit_seed(self, episode: int) -> int:
        """The seed of the fit after ``episode`` under ``fit_rng="episode"``."""
        return self.seed * 1_000_003 + episode

    @property
    def eval_seed(self) -> int:
        """The seed of the held-out evaluation starts: ``start_pose_seed + 100000``."""
        return self.start_pose_seed + EVAL_SEED_OFFSET


@dataclass
class BackendConfig:
    """Where the envs run: this process, worker processes or Ray actors (TorchRL's
    ``Collector``, ``MultiSyncCollector`` and ``RayCollector``, always synchronous)."""

    backend: str = _flag("direct", "direct, process or ray", choices=BACKENDS)
    num_collectors: int = _flag(2, "workers of the process / ray backends")
    options: dict | None = _flag(None, "TorchRL's backend_options (e.g. Ray's remote_configs)")
    max_frames_per_batch: int = _flag(
        MAX_FRAMES_PER_BATCH, "largest batch; an episode is split into equal chunks"
    )

    def __post_init__(self) -> None:
        check_choice("BackendConfig.backend", self.backend, BACKENDS)
        _int_field(self, "num_collectors", 1)
        _int_field(self, "max_frames_per_batch", 1)
        check_instance("BackendConfig.options", self.options, Mapping, optional=True)
        if self.backend == "direct" and self.options:
            raise ValueError("BackendConfig.options need backend='process' or 'ray'.")

    @property
    def remote(self) -> bool:
        """True for the process and Ray backends."""
        return self.backend != "direct"

    @property
    def workers(self) -> int:
        """Collectors: 1 for ``"direct"``, else :attr:`num_collectors`."""
        return self.num_collectors if self.remote else 1


def with_overrides(config: TrainerConfig | None, overrides: dict) -> TrainerConfig:
    """``config`` (default: a new one) with fields replaced; an unknown name is a TypeError."""
    names = {f.name for f in dataclasses.fields(TrainerConfig)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise TypeError(
            f"Unknown settings {unknown}; the TrainerConfig fields are {sorted(names)}."
        )
    return dataclasses.replace(config or TrainerConfig(), **overrides)


def episode_range(config: TrainerConfig, start: int, name: str):
    """The episodes ``start .. episodes - 1``, under a tqdm bar with ``config.progress``."""
    episodes = range(start, config.episodes)
    if not config.progress:
        return episodes
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return episodes
    return tqdm(episodes, total=config.episodes, initial=start, desc=name, leave=False)
