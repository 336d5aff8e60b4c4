"""InteractiveTrainer (the paper's Alg. 3) and the learner-alone evaluation.

Per episode ``i``: every env restarts at the episode's start poses (drawn from a generator
seeded with ``start_pose_seed + i``, so every algorithm gets the same starts); the mixing
policy drives ``horizon`` steps (Alg. 4 inside the policy); every batch is aggregated by the
algorithm's label rule; then the learner trains on the whole aggregated set for ``epochs``
epochs of ``batch_size`` (AdaGrad, lr 1e-3, MSE; the same network continued). Metrics are
logged through a torchrl Logger and a checkpoint is written after every episode.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.record.loggers import CSVLogger, Logger

from torchrl_upms import keys
from torchrl_upms.aggregation import AggregatedDataset
from torchrl_upms.algorithms import Algorithm, make_algorithm
from torchrl_upms.collectors import (
    MAX_FRAMES_PER_BATCH,
    RationalSamplingCollector,
    find_start_pose_env,
    resolve_backend,
)
from torchrl_upms.explorers import AuthorsLaneExplorer, GaussianExplorer, UniformExplorer

EXPLORERS = ("uniform", "gaussian", "authors")
EVAL_SEED_OFFSET = 100_000  # held-out start poses: far from the training seeds


def make_explorer(name: str, action_spec) -> TensorDictModuleBase:
    """``"uniform"`` (default), ``"gaussian"`` (around the learner) or ``"authors"``."""
    if name == "uniform":
        return UniformExplorer(action_spec)
    if name == "gaussian":
        return GaussianExplorer(action_spec)
    if name == "authors":
        return AuthorsLaneExplorer()
    raise ValueError(f"Unknown explorer {name!r}; choose one of {EXPLORERS}.")


def _predict(learner: TensorDictModuleBase, batch: TensorDictBase) -> torch.Tensor:
    """The learner's training-time prediction: ``predict`` (one dropout pass, or every
    ensemble member) when it has one, else its mean action."""
    inputs = [batch.get(k) for k in learner.in_keys]
    if hasattr(learner, "predict"):
        return learner.predict(*inputs)
    return learner(batch.select(*learner.in_keys).clone()).get(keys.LEARNER_ACTION)


def fit(
    learner: TensorDictModuleBase,
    dataset: AggregatedDataset,
    optimizer: torch.optim.Optimizer,
    *,
    epochs: int,
    batch_size: int,
) -> float | None:
    """Trains ``learner`` on every aggregated row for ``epochs`` epochs (MSE). Mean loss."""
    if len(dataset) == 0:
        return None
    learner.train()
    total, count = 0.0, 0
    for _ in range(epochs):
        for batch in dataset.epoch(batch_size):
            pred = _predict(learner, batch)
            loss = (pred - batch.get(keys.LABEL).to(pred)).pow(2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
            count += len(batch)
    return total / count


@torch.no_grad()
def evaluate(
    learner: TensorDictModuleBase,
    env: EnvBase,
    *,
    horizon: int = 512,
    start_poses: torch.Tensor | None = None,
    seed: int | None = None,
    action_key: NestedKey = keys.LEARNER_ACTION,
) -> dict[str, float | None]:
    """The learner alone, deterministic (eval mode), for ``horizon`` steps.

    Args:
        learner: writes ``action_key`` (a teacher module works too, with
            ``action_key=("teacher", "action")``: the teacher's own score on the same starts).
        env: the env (every env of its batch is one robot); with ``respawn="start"`` each
            out-of-bounds event is counted and the robot goes on from its start pose.
        horizon: steps.
        start_poses: held-out start poses ``[num_envs, 3]`` (envs with ``set_start_poses``).
        seed: ``env.set_seed(seed)`` before the reset: fixed evaluation starts for envs that
            draw their own (e.g. gymnasium envs).
        action_key: where ``learner`` writes the action to execute.

    Returns:
        Per robot means: ``eval_out_of_bounds`` (events), ``eval_penalties`` (steps),
        ``eval_laps`` (route distance driven / lap length), ``eval_mean_abs_dist`` (m, from
        ``("lane", "pose")``), ``eval_return``; ``None`` where the env lacks the key.
    """
    was_training = learner.training
    learner.eval()
    try:
        pose_env = find_start_pose_env(env)
        if start_poses is not None:
            if pose_env is None:
                raise ValueError("start_poses given but the env has no set_start_poses().")
            pose_env.set_start_poses(start_poses)
        if seed is not None:
            env.set_seed(int(seed))
        td = env.reset()
        robots = max(1, env.batch_size.numel())
        sums: dict[str, float] = {"oob": 0.0, "pen": 0.0, "dist": 0.0, "ret": 0.0}
        seen = {"oob": False, "pen": False, "dist": False}
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(horizon):
                learner(td)
                td.set(keys.ACTION, td.get(action_key))
                td, next_td = env.step_and_maybe_reset(td)
                step = td.get("next")
                present = set(step.keys(True, True))
                sums["ret"] += float(step.get(keys.REWARD).sum())
                for name, key in (("oob", keys.OUT_OF_BOUNDS), ("pen", keys.PENALTY)):
                    if key in present:
                        seen[name] = True
                        sums[name] += float(step.get(key).sum())
                if keys.LANE_POSE in present:
                    seen["dist"] = True
                    sums["dist"] += float(step.get(keys.LANE_POSE)[..., 0].abs().mean())
                last = step
                td = next_td
        laps = None
        tile_map = getattr(pose_env, "map", None)
        if keys.LANE_PROGRESS in set(last.keys(True, True)) and tile_map is not None:
            laps = float(last.get(keys.LANE_PROGRESS).mean()) / tile_map.route_length
        return {
            "eval_out_of_bounds": sums["oob"] / robots if seen["oob"] else None,
            "eval_penalties": sums["pen"] / robots if seen["pen"] else None,
            "eval_laps": laps,
            "eval_mean_abs_dist": sums["dist"] / horizon if seen["dist"] else None,
            "eval_return": sums["ret"] / robots,
        }
    finally:
        learner.train(was_training)


class InteractiveTrainer:
    """Batched online interactive imitation learning (Alg. 3) with any registered algorithm.

    Args:
        env: the training env, or a callable making it (then the env is seeded with
            ``seed``: here for the direct backend, in every worker for the others; an env
            instance is used as it was made).
        teacher: the teacher (a :class:`~torchrl_upms.teachers.TeacherBase` or module).
        learner: the learner module (e.g. :func:`~torchrl_upms.models.make_state_learner`).
        algorithm: a registered name or an :class:`~torchrl_upms.algorithms.Algorithm`.
        episodes: episodes of the protocol (episode 0: the teacher alone).
        horizon: steps per episode.
        epochs, batch_size: the training phase after every episode.
        optimizer: defaults to ``Adagrad(learner.parameters(), lr=1e-3)``.
        logger: a torchrl ``Logger``; defaults to a ``CSVLogger`` under ``log_dir``.
        checkpoint_dir: write a checkpoint there after every episode (learner, optimizer,
            aggregated rows, RNG states, metrics); ``train(resume=True)`` continues from it.
        explorer: ``"uniform"``, ``"gaussian"``, ``"authors"`` or a module (UA-RS, AggreVaTe).
        seed: seeds torch at the start of :meth:`train`.
        start_pose_seed: episode ``i`` starts at poses drawn with seed ``start_pose_seed + i``.
        eval_env: if given, the learner alone is evaluated on it after every episode, from
            held-out start poses (seed ``start_pose_seed + 100000``).
        eval_horizon: steps of each evaluation (defaults to ``horizon``).
        eval_every: evaluate after every ``eval_every``-th episode and after the last one.
            Envs without start poses are evaluated from ``eval_env.set_seed(eval_seed)``
            (:attr:`eval_seed` = ``start_pose_seed + 100000``): the same starts every time.
        storage: ``"memory"`` or ``"memmap"`` for the aggregated rows.
        log_dir: where the default CSV logger writes.
        progress: show a progress bar (tqdm).
        on_episode: called with each episode's metrics row (e.g. to print a table).
        max_frames_per_batch: the collector's largest batch (an episode is split into chunks).
        backend: ``"direct"``, ``"process"`` or ``"ray"``: where the envs run (see
            :class:`~torchrl_upms.collectors.RationalSamplingCollector`); the other two need
            ``env`` as a factory in an importable module. Training, aggregation and metrics
            stay in this process; the learner's weights reach the workers before every episode.
        num_collectors: workers of the ``"process"``/``"ray"`` backends (default 2).
        backend_options: passed to TorchRL's collector (e.g. Ray's ``remote_configs``).

    With workers, start poses are not scheduled (each worker's env draws its own, seeded from
    ``seed``), and a resumed run restores the learner, optimizer and every aggregated row but
    not the workers' env RNGs: it loses no data but is not bit-identical to an uninterrupted one.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_upms import teacher_state_primer
        >>> from torchrl_upms.envs.lane_following import LaneFollowingEnv
        >>> from torchrl_upms.envs.teachers import PurePursuitTeacher
        >>> from torchrl_upms.models import make_state_learner
        >>> import tempfile
        >>> env = TransformedEnv(LaneFollowingEnv(num_envs=2, obs="state", seed=0),
        ...                      teacher_state_primer())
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
        *,
        episodes: int = 10,
        horizon: int = 512,
        epochs: int = 10,
        batch_size: int = 32,
        optimizer: torch.optim.Optimizer | None = None,
        logger: Logger | None = None,
        checkpoint_dir: str | Path | None = None,
        explorer: str | TensorDictModuleBase = "uniform",
        seed: int = 0,
        start_pose_seed: int = 1234,
        eval_env: EnvBase | None = None,
        eval_horizon: int | None = None,
        eval_every: int = 1,
        storage: str = "memory",
        log_dir: str | Path = "runs",
        progress: bool = True,
        on_episode: Callable[[dict], None] | None = None,
        max_frames_per_batch: int = MAX_FRAMES_PER_BATCH,
        backend: str = "direct",
        num_collectors: int | None = None,
        backend_options: dict | None = None,
    ) -> None:
        self.algorithm = make_algorithm(algorithm) if isinstance(algorithm, str) else algorithm
        self.num_collectors = resolve_backend(backend, env, num_collectors)
        self.backend = backend
        self.backend_options = backend_options
        self._env_factory = env if backend != "direct" else None
        made_here = not isinstance(env, EnvBase)
        self.env = env() if made_here else env
        if made_here and backend == "direct":  # as the workers' envs are: seeded from `seed`
            self.env.set_seed(int(seed))
        self.teacher = teacher
        self.learner = learner
        self.episodes = int(episodes)
        self.horizon = int(horizon)
        self.epochs = int(epochs)
        self.batch_size = int(batch_size)
        self.seed = int(seed)
        self.start_pose_seed = int(start_pose_seed)
        self.eval_env = eval_env
        self.eval_horizon = int(eval_horizon or horizon)
        self.eval_every = max(1, int(eval_every))
        self.eval_seed = self.start_pose_seed + EVAL_SEED_OFFSET
        self.progress = progress
        self.on_episode = on_episode
        self.checkpoint_dir = Path(checkpoint_dir) if checkpoint_dir is not None else None
        self.optimizer = optimizer or torch.optim.Adagrad(learner.parameters(), lr=1e-3)
        self.logger = logger or CSVLogger(
            exp_name=f"{self.algorithm.name}-seed{self.seed}", log_dir=str(log_dir)
        )
        if isinstance(explorer, str):
            explorer = make_explorer(explorer, self.env.action_spec)
        self.explorer = explorer
        self.policy = self.algorithm.make_policy(
            teacher, learner, explorer if self.algorithm.explorer else None
        )
        self.num_envs = max(1, self.env.batch_size.numel()) * self.num_collectors
        self.dataset = AggregatedDataset(
            list(learner.in_keys),
            max_size=self.episodes * self.horizon * self.num_envs,
            label_rule=self.algorithm.labels,
            storage=storage,
            scratch_dir=None if storage == "memory" else self._scratch_dir(),
            seed=self.seed,
        )
        self.metrics: list[dict[str, Any]] = []
        self._collector: RationalSamplingCollector | None = None
        self._max_frames_per_batch = max_frames_per_batch

    def _scratch_dir(self) -> str:
        base = self.checkpoint_dir or Path("runs")
        return str(base / "memmap")

    # ------------------------------------------------------------ start poses
    def start_poses(self, episode: int, env: EnvBase | None = None) -> torch.Tensor | None:
        """The start poses of ``episode`` (None if the env cannot take start poses, and for
        the training env with the ``"process"``/``"ray"`` backends)."""
        if env is None and self.backend != "direct":
            return None
        pose_env = find_start_pose_env(env or self.env)
        if pose_env is None:
            return None
        gen = torch.Generator(device=pose_env.device).manual_seed(self.start_pose_seed + episode)
        return pose_env.sample_start_poses(pose_env.num_envs, generator=gen)

    # ----------------------------------------------------------------- train
    def train(self, resume: bool = False) -> list[dict[str, Any]]:
        """Runs the remaining episodes; returns one metrics row per episode (all of them)."""
        torch.manual_seed(self.seed)
        if self._collector is None:
            remote = self.backend != "direct"
            self._collector = RationalSamplingCollector(
                self._env_factory if remote else self.env,
                self.policy,
                horizon=self.horizon,
                max_frames_per_batch=self._max_frames_per_batch,
                backend=self.backend,
                num_collectors=self.num_collectors if remote else None,
                backend_options=self.backend_options,
                seed=self.seed if remote else None,
                local_env=self.env if remote else None,
            )
        start = 0
        if resume and self.checkpoint_dir is not None and self._checkpoint_path().exists():
            start = self.load_checkpoint() + 1
        bar = self._progress_bar(start)
        try:
            for episode in range(start, self.episodes):
                row = self._run_episode(episode)
                self.metrics.append(row)
                for name, value in row.items():
                    if isinstance(value, (int, float)) and not isinstance(value, bool):
                        self.logger.log_scalar(name, float(value), step=episode)
                if self.checkpoint_dir is not None:
                    self.save_checkpoint(episode)
                if self.on_episode is not None:
                    self.on_episode(row)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(
                        interventions=row["interventions"],
                        oob=row["safety_violations"],
                        rows=row["dataset_size"],
                    )
        finally:
            if bar is not None:
                bar.close()
        return self.metrics

    def _progress_bar(self, start: int):
        if not self.progress:
            return None
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return None
        return tqdm(total=self.episodes, initial=start, desc=self.algorithm.name, leave=False)

    def _run_episode(self, episode: int) -> dict[str, Any]:
        metrics = self._collector.run_episode(
            episode, self.dataset, start_poses=self.start_poses(episode)
        )
        loss = fit(
            self.learner,
            self.dataset,
            self.optimizer,
            epochs=self.epochs,
            batch_size=self.batch_size,
        )
        row: dict[str, Any] = {
            "algorithm": self.algorithm.name,
            "seed": self.seed,
            "episode": episode,
            **metrics,
            "dataset_size": len(self.dataset),
            "loss": loss,
        }
        last = episode == self.episodes - 1
        if self.eval_env is not None and (last or (episode + 1) % self.eval_every == 0):
            poses = self.start_poses(EVAL_SEED_OFFSET, self.eval_env)
            row.update(
                evaluate(
                    self.learner,
                    self.eval_env,
                    horizon=self.eval_horizon,
                    start_poses=poses,
                    seed=self.eval_seed if poses is None else None,
                )
            )
        return row

    # ------------------------------------------------------------ checkpoint
    def _checkpoint_path(self) -> Path:
        return self.checkpoint_dir / "checkpoint"

    def _env_rngs(self) -> list[torch.Generator]:
        out = []
        trained = self.env if self.backend == "direct" else None  # workers' RNGs stay there
        for env in (trained, self.eval_env):
            base = find_start_pose_env(env) if env is not None else None
            if base is not None and isinstance(getattr(base, "rng", None), torch.Generator):
                out.append(base.rng)
        return out

    def save_checkpoint(self, episode: int) -> Path:
        """Writes the state after ``episode`` (atomically: a temp dir, then a rename)."""
        final = self._checkpoint_path()
        tmp = final.with_name(final.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        torch.save(self.learner.state_dict(), tmp / "learner.pt")
        torch.save(self.optimizer.state_dict(), tmp / "optimizer.pt")
        self.dataset.dump(tmp / "dataset")
        state = {
            "episode": episode,
            "algorithm": self.algorithm.name,
            "metrics": self.metrics,
            "torch_rng": torch.get_rng_state(),
            "env_rngs": [g.get_state() for g in self._env_rngs()],
        }
        torch.save(state, tmp / "state.pt")
        old = final.with_name(final.name + ".old")
        shutil.rmtree(old, ignore_errors=True)
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
        return final

    def load_checkpoint(self) -> int:
        """Restores the last checkpoint; returns the episode it was written after."""
        path = self._checkpoint_path()
        state = torch.load(path / "state.pt", weights_only=False)
        if state["algorithm"] != self.algorithm.name:
            raise ValueError(
                f"The checkpoint at {path} is of {state['algorithm']!r}, not "
                f"{self.algorithm.name!r}."
            )
        self.learner.load_state_dict(torch.load(path / "learner.pt", weights_only=False))
        self.optimizer.load_state_dict(torch.load(path / "optimizer.pt", weights_only=False))
        self.dataset.load(path / "dataset")
        self.metrics = list(state["metrics"])
        torch.set_rng_state(state["torch_rng"])
        for gen, saved in zip(self._env_rngs(), state["env_rngs"], strict=True):
            gen.set_state(saved)
        return int(state["episode"])

    def close(self) -> None:
        """Stops the collector."""
        if self._collector is not None:
            self._collector.shutdown()
            self._collector = None


__all__ = ["InteractiveTrainer", "evaluate", "fit", "make_explorer"]
