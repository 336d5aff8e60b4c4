"""InteractiveCollector: the episodes of a mixing policy through TorchRL's collectors.

The per-step choice (UA-RPM / UA-RS, or a baseline's rule) lives in the policy; this collector
runs the episode protocol around it: every episode starts with a reset of every env at the
episode's start poses (when the env is a :class:`~torchrl_upms.contracts.StartPoseEnv`), lasts
``horizon`` steps, and yields its batches. What happens to them (aggregation, metrics) is the
caller's: :class:`~torchrl_upms.trainers.trainer.InteractiveTrainer`.

The env contract: any TorchRL env (batched or not) with an action spec and the keys the
learner and the teacher read. Collection scales through TorchRL's own backends
(:class:`~torchrl_upms.config.BackendConfig`): ``"process"`` (a ``MultiSyncCollector``) or
``"ray"`` (a ``RayCollector``), always synchronous, so an episode is the same ``horizon``
steps on every worker. Before every episode the collector calls ``update_policy_weights_()``:
the learner's weights and the policy's ``schedule`` buffer (episode index, horizon) reach every
worker, which is how a worker's DAgger beta or teacher-only first episode follow the trainer.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from torchrl_upms._utils.compat import collector_worker_processes, ray_remote_collectors
from torchrl_upms.collectors.workers import watch_workers
from torchrl_upms.config import BackendConfig
from torchrl_upms.contracts import find_start_pose_env
from torchrl_upms.mixing.base import MixPolicyBase


def seed_env(env: EnvBase, seed: int) -> None:
    """``env.set_seed(seed)``, or a ``ValueError`` saying that ``env`` cannot be seeded (its
    episodes would not start from the same states for every algorithm)."""
    try:
        env.set_seed(seed)
    except NotImplementedError as err:
        raise ValueError(
            f"{type(env).__name__} cannot be seeded (set_seed: {err}), so every algorithm's "
            "episodes would start elsewhere: give it _set_seed (or start poses: StartPoseEnv)."
        ) from err


def chunk_steps(horizon: int, num_envs: int, max_frames: int) -> int:
    """The largest divisor of ``horizon`` with ``num_envs * steps <= max_frames``.

    Examples:
        >>> chunk_steps(512, 64, 16384), chunk_steps(10, 3, 20)
        (256, 5)
    """
    best = 1
    for steps in range(1, horizon + 1):
        if horizon % steps == 0 and steps * num_envs <= max_frames:
            best = steps
    return best


def scheduled(policy: Any) -> bool:
    """Whether ``policy`` is told each episode's index and horizon: a
    :class:`~torchrl_upms.mixing.base.MixPolicyBase`, or a wrapper of one with its
    ``set_episode`` (:class:`~torchrl_upms.fleet.policy.FleetPolicy`)."""
    return isinstance(policy, MixPolicyBase) or callable(getattr(policy, "set_episode", None))


def check_env_for_backend(env: Any, backend: BackendConfig) -> None:
    """Raises a ``TypeError`` if ``env`` is an instance where the backend needs a factory."""
    if backend.remote and isinstance(env, EnvBase):
        raise TypeError(
            f"backend={backend.backend!r} needs an env factory (a callable defined in an "
            f"importable module, made again in every worker), got an env instance "
            f"({type(env).__name__})."
        )


class InteractiveCollector:
    """Runs the interactive-learning episode protocol with a mixing policy.

    Args:
        env: a TorchRL env (batched or not), or a callable making one. The ``"process"`` and
            ``"ray"`` backends need the callable, defined in an importable module (workers
            unpickle it); every worker makes its own env with it.
        policy: a :class:`~torchrl_upms.mixing.base.MixPolicyBase` or a wrapper of one with its
            ``set_episode`` (told the episode index and horizon before each episode), or any
            policy module.
        horizon: steps per episode.
        backend: where the envs run (default: this process).
        seed: seeds the collector's envs (TorchRL's ``set_seed``: each worker gets its own
            seed derived from it); None leaves them as made.
        local_env: with workers, an env made by the same factory, read for the batch size and
            specs (saves making one here); never stepped.
        collector_kwargs: extra arguments of ``torchrl.collectors.Collector``.

    Explicit start poses (``start_poses`` of :meth:`episode`) need the direct backend: with
    workers, every env draws its start poses from its own seeded generator.

    Examples:
        >>> from torchrl_upms import RationalMixPolicy
        >>> from torchrl_upms.envs import LaneFollowingEnv, PurePursuitTeacher, with_teacher_state
        >>> from torchrl_upms.modules.models import make_state_learner
        >>> env = with_teacher_state(LaneFollowingEnv("udem1", num_envs=4, obs="state", seed=0))
        >>> policy = RationalMixPolicy(PurePursuitTeacher(env.base_env.map),
        ...                            make_state_learner(7), teacher_first_episode=True)
        >>> collector = InteractiveCollector(env, policy, horizon=64)
        >>> batches = list(collector.episode(0))  # episode 0: the teacher drives
        >>> queried = sum(int(b["teacher", "queried"].sum()) for b in batches)
        >>> [b.batch_size for b in batches], queried
        ([torch.Size([4, 64])], 256)
        >>> collector.shutdown()
    """

    def __init__(
        self,
        env: EnvBase | Callable[[], EnvBase],
        policy: Any,
        *,
        horizon: int,
        backend: BackendConfig | None = None,
        seed: int | None = None,
        local_env: EnvBase | None = None,
        collector_kwargs: dict | None = None,
    ) -> None:
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an int >= 1, got {horizon!r}.")
        backend = backend or BackendConfig()
        check_env_for_backend(env, backend)
        self.backend = backend
        if isinstance(env, EnvBase):
            local_env = env
        self._owns_env = local_env is None
        # With workers this local env only tells the batch size and specs; it is never stepped.
        self.env = local_env if local_env is not None else env()
        self.policy = policy
        self.horizon = int(horizon)
        self.num_envs = max(1, self.env.batch_size.numel()) * backend.workers
        self.steps_per_batch = chunk_steps(
            self.horizon, self.num_envs, backend.max_frames_per_batch
        )
        kwargs = {"auto_register_policy_transforms": False, **(collector_kwargs or {})}
        if scheduled(policy):  # the collector calls it once at init
            policy.set_episode(0, self.horizon)
        if backend.backend == "ray":  # the per-actor collectors take the Collector arguments
            kwargs = {"collector_kwargs": kwargs}
        if backend.remote:
            kwargs.update(
                backend=backend.backend,
                num_collectors=backend.workers,
                sync=True,
                backend_options=dict(backend.options or {}),
            )
        frames = self.num_envs * self.steps_per_batch
        self.collector = Collector(
            env if backend.remote else self.env,
            policy,
            frames_per_batch=frames,
            # RayCollector reads -1 as "no frames", not "endless": a huge multiple of the batch
            total_frames=frames * (sys.maxsize // frames) if backend.remote else -1,
            **kwargs,
        )
        if seed is not None:
            self.collector.set_seed(int(seed))
        self._start_env = None if backend.remote else find_start_pose_env(self.env)

    def episode(
        self,
        episode: int,
        start_poses: torch.Tensor | None = None,
        reset_seed: int | None = None,
    ) -> Iterator[TensorDictBase]:
        """Resets every env (at ``start_poses`` if given) and yields the episode's batches
        (``[*env batch, steps]`` each, ``horizon`` steps in all).

        ``reset_seed``: for an env that takes no start poses (a gymnasium env), the env is
        seeded with it (``env.set_seed``: gymnasium's ``reset(seed=...)``, robot ``i`` of a
        vector env ``reset_seed + i``) before the reset, so that every algorithm's episode
        starts from the same states; the env's later resets within the episode follow its own
        generator. With workers (``backend`` process or ray) each worker's env keeps its own
        seeding (``seed`` at construction).
        """
        if scheduled(self.policy):
            self.policy.set_episode(episode, self.horizon)
        if start_poses is not None:
            if self._start_env is None:
                raise ValueError(
                    f"start_poses were given but {type(self.env).__name__} has no "
                    "set_start_poses() reachable with backend="
                    f"{self.backend.backend!r}; pass start_poses=None (workers' envs draw "
                    "their own)."
                )
            self._start_env.set_start_poses(start_poses)
        elif reset_seed is not None and not self.backend.remote and self._start_env is None:
            seed_env(self.env, int(reset_seed))
        if self.backend.remote:
            with self._watch(f"before episode {episode} (sending the weights)"):
                self.collector.update_policy_weights_()
        with self._watch(f"at the reset of episode {episode}"):
            self._reset_envs()
        for _ in range(self.horizon // self.steps_per_batch):
            with self._watch(f"during episode {episode}"):
                batch = self.collector.next()
            if batch is None:
                raise RuntimeError(f"The {self.backend.backend!r} collector stopped mid-episode.")
            yield batch

    def _watch(self, when: str):
        """Process workers are watched while the collector waits on them (no wait on a dead
        one: :func:`~torchrl_upms.collectors.workers.watch_workers`)."""
        procs = (
            collector_worker_processes(self.collector)
            if self.backend.backend == "process"
            else None
        )
        return watch_workers(procs, when) if procs else contextlib.nullcontext()

    def _reset_envs(self) -> None:
        if self.backend.backend == "ray":  # RayCollector has no reset(): reset each actor's
            import ray

            ray.get([worker.reset.remote() for worker in ray_remote_collectors(self.collector)])
        else:
            self.collector.reset()

    def shutdown(self) -> None:
        """Stops the collector and its workers (an env passed as an instance stays open)."""
        if self.backend.remote:
            self.collector.shutdown()
        else:
            self.collector.shutdown(close_env=False)
        if self._owns_env and not self.env.is_closed:
            self.env.close()


RationalSamplingCollector = InteractiveCollector  # the name of the first releases
