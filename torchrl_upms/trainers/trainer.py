"""InteractiveTrainer: the paper's Alg. 3 (batched online interactive imitation learning).

Per episode ``i``: every env restarts at start poses drawn with seed ``start_pose_seed + i``
(the same for every algorithm; an env without start poses, a gymnasium env, is seeded with it
before its reset instead, ``InteractiveCollector.episode``'s ``reset_seed``, unless
``config.reset_seeds == "run"``); the mixing policy drives ``horizon`` steps; every batch is
aggregated by the algorithm's label rule and tallied; then the learner trains on the whole
aggregated set (:class:`~torchrl_upms.trainers.losses.ImitationLoss`, AdaGrad at 1e-3, ``epochs`` x
``batch_size``), and the rule's own models
(:class:`~torchrl_upms.mixing.episode_models.EpisodeModel`: SafeDAgger's classifier,
ThriftyDAgger's critic, the calibration of UPMS) see every batch and are fitted after it. A
checkpoint is written, then the metrics are logged. The protocol's options of a reference that
runs otherwise (HACO's HG-DAgger): ``config.teacher_episodes`` teacher-only episodes (a longer
warm start), a fit only after every ``config.fit_every``-th episode after it (rounds), and
``config.refit == "scratch"`` (new weights and a cleared optimizer state before each fit).

Demonstrations (``demonstrations=``, :mod:`~torchrl_upms.trainers.demonstration_checks`) join the
aggregated set before episode 0's rows; with ``config.skip_first_episode`` they stand in for
episode 0, which is then not collected (its row counts no steps; the learner is fitted on
them). A run that resumes after episode 0 finds them in its checkpoint.

A :class:`~torchrl_upms.fleet.teacher.FleetTeacher` as the teacher runs the protocol on a
fleet: M teachers for the env's N robots, allocated every step (:mod:`~torchrl_upms.fleet`);
the rows get the fleet's metrics (ROHE, idle robot-steps, hard resets, utilisation).

An :class:`~torchrl_upms.contracts.IntermittentTeacher` (a person) labels only the rows where
it gave its command: elsewhere ``("teacher", "queried")`` is cleared before the batch is
tallied and aggregated (:func:`~torchrl_upms.trainers.aggregation.keep_given_labels`).

The trainer runs over the run's built parts
(:class:`~torchrl_upms.trainers.trainer_parts.TrainerParts`: the env, the algorithm and its
mixing policy, the explorer, the rule's own models, the aggregated dataset, the optimizer and
loss, the logger, the evaluation schedule, the record and the checkpoint):
:meth:`InteractiveTrainer.from_parts` takes them as built
(:func:`~torchrl_upms.trainers.trainer_parts.make_parts`, or the run builder from a run spec),
and its convenience signature is a thin front that makes them from its arguments, every
argument checked first, each named when of the wrong kind, before any folder is made.
:func:`train_epochs` is the training phase of an episode (epochs of minibatches over every
row).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.trainers.aggregation import AggregatedDataset
    >>> from torchrl_upms.trainers.losses import ImitationLoss
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> learner = make_state_learner(3)
    >>> data = AggregatedDataset(["observation"], max_size=8)
    >>> _ = data.buffer.extend(TensorDict(
    ...     {"observation": torch.randn(8, 3), "label": torch.zeros(8, 2)}, [8]))
    >>> loss = train_epochs(data, ImitationLoss(learner), torch.optim.Adagrad(
    ...     learner.parameters(), lr=1e-3), epochs=2, batch_size=4)
    >>> loss > 0
    True
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule
from torchrl.record.loggers import Logger

from torchrl_upms._utils.locks import hold_lock
from torchrl_upms.checks import check_instance
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.config import BackendConfig, TrainerConfig, episode_range
from torchrl_upms.contracts import EvalMetricsFn, draw_start_poses
from torchrl_upms.fleet.metrics import FleetTally, run_totals
from torchrl_upms.mixing.episode_models import module_device
from torchrl_upms.modules.reinitialise import reinitialise
from torchrl_upms.record.loggers import log_row
from torchrl_upms.run_spec import protocol_differences
from torchrl_upms.trainers.aggregation import keep_given_labels
from torchrl_upms.trainers.algorithms import Algorithm
from torchrl_upms.trainers.run_checkpoint import RunCheckpoint
from torchrl_upms.trainers.run_files import (
    CONFIG_FILE,
    RUN_ID,
    RunMismatchError,
    new_run_id,
    read_run_config,
    save_learner,
    write_run_config,
)
from torchrl_upms.trainers.tally import EpisodeTally
from torchrl_upms.trainers.trainer_parts import TrainerParts, make_parts


def train_epochs(
    dataset,
    loss: LossModule,
    optimizer: torch.optim.Optimizer,
    *,
    epochs: int,
    batch_size: int,
    hooks: Sequence[Callable[[int, int], None]] = (),
) -> float | None:
    """Minimises ``loss`` (its ``"loss_imitation"``) over every row of ``dataset`` for
    ``epochs`` shuffled epochs in minibatches of ``batch_size``; the mean loss per row (None
    when nothing was trained).

    Args:
        dataset: an :class:`~torchrl_upms.trainers.aggregation.AggregatedDataset` (its ``epochs``).
        loss: the loss module; its learner is put in training mode.
        optimizer: steps once per minibatch.
        epochs, batch_size: the phase's length and minibatch size.
        hooks: called ``hook(done, total)`` after every minibatch (``total`` in the phase).
    """
    loss.learner.train()
    total, count = 0.0, 0
    phase = epochs * -(-len(dataset) // batch_size)  # minibatches in this phase
    for done, batch in enumerate(dataset.epochs(epochs, batch_size), 1):
        value = loss(batch)["loss_imitation"]
        optimizer.zero_grad()
        value.backward()
        optimizer.step()
        total, count = total + float(value.detach()) * len(batch), count + len(batch)
        for hook in hooks:
            hook(done, phase)
    return total / count if count else None


class InteractiveTrainer:
    """Batched online interactive imitation learning with any registered algorithm.

    Args:
        env: the training env, or a callable making it (then seeded with ``config.seed``:
            here for the direct backend, in every worker for the others).
        teacher, learner: the teacher and learner modules (the mixing policy's contracts).
        algorithm: a registered name or an :class:`~torchrl_upms.trainers.algorithms.Algorithm`.
        config: the protocol's settings (:class:`~torchrl_upms.config.TrainerConfig`);
            ``**overrides`` replace single fields (``episodes=3``).
        backend: where the envs run (:class:`~torchrl_upms.config.BackendConfig`); with
            workers, ``env`` must be a factory in an importable module. Training, aggregation
            and metrics stay in this process; the weights reach the workers every episode.
        optimizer: defaults to ``Adagrad(learner.parameters(), lr=1e-3)``.
        logger: a torchrl ``Logger``; defaults to ``config.logger`` (CSV) under
            ``config.log_dir`` (:func:`~torchrl_upms.record.loggers.make_logger`).
        explorer: a name of :data:`~torchrl_upms.modules.explorers.EXPLORERS` or a module.
        eval_env: if given, the learner alone is evaluated on it from held-out starts
            (:class:`~torchrl_upms.collectors.evaluation.Evaluation`, seed ``start_pose_seed +
            100000``).
        eval_metrics: the env's evaluation extras (:class:`~torchrl_upms.contracts.EvalMetricsFn`).
        demonstrations: labelled rows that seed the aggregated set before episode 0 (a
            TensorDict ``[N]``, see :mod:`~torchrl_upms.trainers.demonstration_checks`; read one
            with :func:`~torchrl_upms.data.demonstrations.load_demonstrations`), checked
            against the env's specs here.

    The parts (env, policy, models, dataset, optimizer, logger, evaluation, checkpoint) are
    made from these arguments by :func:`~torchrl_upms.trainers.trainer_parts.make_parts`, every
    argument checked first (each named when of the wrong kind, before any folder is made), and
    read as the trainer's attributes (``trainer.policy``); the protocol runs over them
    (:meth:`from_parts` takes parts already built). With workers, each worker's env draws its own
    start poses, and a resumed run restores every aggregated row but not the workers' env RNGs
    (no data lost, not bit-identical).

    Examples:
        >>> import tempfile
        >>> from torchrl_upms.envs import LaneFollowingEnv, PurePursuitTeacher, with_teacher_state
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> env = with_teacher_state(LaneFollowingEnv(num_envs=2, obs="state", seed=0))
        >>> trainer = InteractiveTrainer(
        ...     env, PurePursuitTeacher(), make_state_learner(7), "upms-ne-sl",
        ...     episodes=2, horizon=32, epochs=1, log_dir=tempfile.mkdtemp(), progress=False)
        >>> rows = trainer.train()
        >>> [r["interventions"] for r in rows][0]  # episode 0: the teacher, 2 envs x 32 steps
        64
    """

    def __init__(
        self,
        env: EnvBase | Callable[[], EnvBase],
        teacher: TensorDictModuleBase,
        learner: TensorDictModuleBase,
        algorithm: str | Algorithm,
        config: TrainerConfig | None = None,
        *,
        backend: BackendConfig | None = None,
        optimizer: torch.optim.Optimizer | None = None,
        logger: Logger | None = None,
        explorer: str | TensorDictModuleBase = "uniform",
        eval_env: EnvBase | None = None,
        eval_metrics: EvalMetricsFn | None = None,
        demonstrations: TensorDictBase | None = None,
        **overrides: Any,
    ) -> None:
        self._adopt(
            make_parts(
                env,
                teacher,
                learner,
                algorithm,
                config,
                backend=backend,
                optimizer=optimizer,
                logger=logger,
                explorer=explorer,
                eval_env=eval_env,
                eval_metrics=eval_metrics,
                demonstrations=demonstrations,
                **overrides,
            )
        )

    @classmethod
    def from_parts(cls, parts: TrainerParts) -> InteractiveTrainer:
        """The trainer over built parts (:func:`~torchrl_upms.trainers.trainer_parts.make_parts`,
        or the run builder's), as TorchRL's ``Trainer`` takes its collector, loss and
        optimizer; a part may be replaced before (another logger, another evaluation)."""
        check_instance("parts", parts, TrainerParts)
        self = cls.__new__(cls)
        self._adopt(parts)
        return self

    def _adopt(self, parts: TrainerParts) -> None:
        """The run's parts, and the protocol's state."""
        self.parts = parts
        self.metrics: list[dict[str, Any]] = []
        self.run_id = new_run_id()  # a resumed run takes its checkpoint's
        # Observers of the protocol (the trainer's register_*_hook) and its state.
        self.episode_hooks: list[Callable[[dict], None]] = []
        self.training_hooks: list[Callable[[int, int], None]] = []
        self.stop_requested = False
        self._collector: InteractiveCollector | None = None

    def __getattr__(self, name: str) -> Any:
        """A part of the run (``trainer.policy``, ``trainer.dataset``, ...: the fields of
        :class:`~torchrl_upms.trainers.trainer_parts.TrainerParts`), unless one of the same
        name was set on the trainer since."""
        parts = self.__dict__.get("parts")
        if parts is None or name.startswith("__") or not hasattr(parts, name):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        return getattr(parts, name)

    def register_episode_hook(self, hook: Callable[[dict], None]) -> None:
        """Calls ``hook(row)`` with every episode's metrics (e.g. to print a table)."""
        self.episode_hooks.append(hook)

    def register_training_hook(self, hook: Callable[[int, int], None]) -> None:
        """Calls ``hook(done, total)`` after every minibatch of a training phase (``total``
        minibatches in the phase), e.g. for a progress screen."""
        self.training_hooks.append(hook)

    def request_stop(self) -> None:
        """Ends the run cleanly: the current episode stops after its current batch, its rows
        are aggregated and trained on, the checkpoint is written and :meth:`train` returns.
        Safe to call from a callback (a human teacher's quit key)."""
        self.stop_requested = True

    def start_poses(self, episode: int) -> torch.Tensor | None:
        """The start poses of ``episode`` (None if the env takes none, or with workers)."""
        seed = self.config.start_pose_seed + episode
        return None if self.backend.remote else draw_start_poses(self.env, seed)

    # ----------------------------------------------------------------- train
    def train(self, resume: bool = False) -> list[dict[str, Any]]:
        """Runs the remaining episodes; returns one metrics row per episode (all of them).

        With a ``checkpoint_dir``, the run folder's lock is held throughout (a second writer
        is refused: :class:`~torchrl_upms._utils.locks.FolderLockedError`), a resumed
        checkpoint is checked against the folder's run first
        (:class:`~torchrl_upms.trainers.run_files.RunMismatchError`: nothing is written
        then), and ``config.json`` is written after that, before episode 0. Torch runs
        ``config.threads`` threads meanwhile (one by default), and its own setting again after."""
        threads = torch.get_num_threads()
        if self.config.threads is not None:  # torch's setting back when train() returns
            torch.set_num_threads(self.config.threads)
        try:
            if self.config.checkpoint_dir is None:
                return self._train(resume)
            folder = self.config.checkpoint_dir
            with hold_lock(folder, f"The run folder {folder}"):
                return self._train(resume)
        finally:
            torch.set_num_threads(threads)

    def _train(self, resume: bool) -> list[dict[str, Any]]:
        self.stop_requested = False
        torch.manual_seed(self.config.seed)
        if self._collector is None:  # workers make their envs and are seeded from config.seed
            remote = self.backend.remote
            self._collector = InteractiveCollector(
                self.env_factory if remote else self.env,
                self.policy,
                horizon=self.config.horizon,
                backend=self.backend,
                seed=self.config.seed if remote else None,
                local_env=self.env,
            )
        start = 0
        if resume and self.checkpoint is not None and self.checkpoint.exists():
            start = self.load_checkpoint() + 1  # its own checks first: another run's files
            self._check_same_protocol()
        if self.config.checkpoint_dir is not None:  # every check passed: how the run was made
            self._bind_run()
        for episode in episode_range(self.config, start, self.algorithm.name):
            row = self._run_episode(episode)
            self.metrics.append(row)
            if self.checkpoint is not None:
                self.save_checkpoint(episode)
            log_row(self.logger, row, episode)
            for hook in self.episode_hooks:
                hook(row)
            if self.stop_requested:
                break
        if self.config.checkpoint_dir is not None:  # the final learner, beside config.json
            save_learner(self.config.checkpoint_dir, self.learner)
        return self.metrics

    def _run_episode(self, episode: int) -> dict[str, Any]:
        fleet = self.fleet
        fleet_tally = None if fleet is None else FleetTally(fleet.num_teachers, fleet.num_robots)
        tally, added = EpisodeTally(fleet_tally), 0
        seeded = episode == 0 and self.demonstrations is not None
        if seeded:  # before the episode's own rows (resumed runs have them in the checkpoint)
            added += self.dataset.add_rows(self.demonstrations)
        skipped, collector = episode == 0 and self.config.skip_first_episode, self._collector
        assert collector is not None  # made by train()
        seed = None  # reset_seeds="episode": the same starts for every algorithm
        if self.config.reset_seeds == "episode":
            seed = self.config.start_pose_seed + episode
        batches = () if skipped else collector.episode(episode, self.start_poses(episode), seed)
        for batch in batches:
            batch = keep_given_labels(self.teacher, batch)
            tally.add(batch)
            added += self.dataset.extend(batch, episode)
            if self.record is not None:  # every row (config.record)
                self.record.append(batch, episode)
            self.models.observe(batch)
            if self.stop_requested:  # the episode ends here (a shorter last episode)
                break
        row = {"algorithm": self.algorithm.name, "seed": self.config.seed, "episode": episode}
        row.update(tally.result(), rows_added=added, num_envs=self.num_envs)
        if fleet is not None:  # the run so far: cumulative successes, ROHE
            row.update(run_totals(self.metrics, row))
        if seeded and self.demonstrations is not None:
            row.update(demonstrations=len(self.demonstrations))
        row.update(dataset_size=len(self.dataset), loss=self.fit(episode))
        row.update(self.models.fit(self.dataset, self.learner))
        if self.evaluation is not None:
            if self.evaluation.due(episode, last=episode == self.config.episodes - 1):
                row.update(self.evaluation(self.learner))
        return row

    def fit(self, episode: int) -> float | None:
        """Trains the learner on every aggregated row for ``epochs`` epochs after ``episode``
        when a fit is due then (``config.fit_due``: every episode by default; a round of
        ``fit_every`` episodes after a warm start of ``teacher_episodes``); the mean loss, None
        when none is due. With ``config.refit == "scratch"`` the learner's weights are drawn
        anew and the optimizer's state cleared first (HACO's HG-DAgger trains a new ensemble
        after every round, ``haco/run_baselines/train_hg_dagger.py`` lines 118-126 at
        16aa2b3). Under ``config.fit_rng == "episode"`` its random numbers (the new weights,
        dropout) come from ``config.fit_seed(episode)`` and torch's global RNG is left as it
        was."""
        if not self.config.fit_due(episode):
            return None
        epochs, size, hooks = self.config.epochs, self.config.batch_size, self.training_hooks

        def phase() -> float | None:
            if self.config.refit == "scratch":
                reinitialise(self.learner)
                self.optimizer.state.clear()  # no moments of the last fit's weights
            return train_epochs(
                self.dataset,
                self.loss,
                self.optimizer,
                epochs=epochs,
                batch_size=size,
                hooks=hooks,
            )

        if self.config.fit_rng == "global":
            return phase()
        device = module_device(self.learner)
        with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
            torch.manual_seed(self.config.fit_seed(episode))
            return phase()

    # ------------------------------------------------------------ checkpoint
    def _bind_run(self) -> None:
        """The run's id (a resumed checkpoint's, else this run's) in its checkpoint, record and
        ``config.json``, which is written now."""
        assert self.checkpoint is not None and self.config.checkpoint_dir is not None
        self.run_id = self.checkpoint.run_id or self.run_id
        self.checkpoint.run_id = self.run_id
        if self.record is not None:
            self.record.info[RUN_ID] = self.run_id
        write_run_config(self.config.checkpoint_dir, {**self.run_settings, RUN_ID: self.run_id})

    def _check_same_protocol(self) -> None:
        """A resumed run keeps the protocol its ``config.json`` says it was made with
        (:func:`~torchrl_upms.run_spec.protocol_differences`): a change is a
        :class:`~torchrl_upms.trainers.run_files.RunMismatchError` naming every field, before
        anything is written."""
        assert self.config.checkpoint_dir is not None
        path = Path(self.config.checkpoint_dir) / CONFIG_FILE
        if not path.is_file():
            return  # a run stopped before it started: nothing to compare
        changed = protocol_differences(read_run_config(path.parent), self.run_settings)
        if changed:
            raise RunMismatchError(
                f"{path}: a resumed run keeps the protocol it was made with; this run changes "
                f"{'; '.join(changed)} (train it anew in another folder)"
            )

    def save_checkpoint(self, episode: int) -> Path:
        """Writes the state after ``episode`` atomically (learner, optimizer, rows, RNGs)."""
        return self._require_checkpoint().save(episode, self.metrics)

    def load_checkpoint(self) -> int:
        """Restores the last complete checkpoint; returns the episode it was written after."""
        episode, self.metrics = self._require_checkpoint().load()
        return episode

    def _require_checkpoint(self) -> RunCheckpoint:
        if self.checkpoint is None:
            raise ValueError("This trainer has no checkpoint_dir: nothing to save or load.")
        return self.checkpoint

    def close(self) -> None:
        """Stops the collector, and closes the env if the trainer made it from a factory (its
        worker processes, e.g. a ``ParallelEnv``'s, end here); an env passed as an instance
        stays open."""
        if self._collector is not None:
            self._collector.shutdown()
            self._collector = None
        if self.owns_env and not self.env.is_closed:
            self.env.close()
