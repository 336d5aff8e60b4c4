"""RationalSamplingCollector: episodes of a mixing policy through a TorchRL ``Collector``.

The per-step choice (UA-RPM / UA-RS, or a baseline's rule) lives in the policy; this
collector runs the episode protocol around it: every episode starts with a reset of every env
at the episode's start poses (when the env supports scheduled start poses), lasts ``horizon``
steps, hands every batch to the aggregated dataset and tallies the episode's metrics.

The env contract: any TorchRL env (batched or not) with an action spec and the keys the
learner and the teacher read. ``"penalty"`` and ``"out_of_bounds"`` (``[*B, 1]`` per step)
are optional: without them their metrics are ``None`` (unavailable), not zero. Start poses
are optional too: an env (or the base env under transforms) with ``set_start_poses`` gets the
same poses for every algorithm; any other env starts where its own seeded reset puts it.

Collection scales through TorchRL's own backends: ``backend="process"`` (a
``MultiSyncCollector`` of ``num_collectors`` worker processes) or ``backend="ray"`` (a
``RayCollector`` of ``num_collectors`` actors), always synchronous, so an episode is the same
``horizon`` steps on every worker. The batches, the aggregation and the metrics stay in the
calling process. Before every episode the collector calls ``update_policy_weights_()``: the
learner's weights and the policy's ``schedule`` buffer (episode index, horizon) reach every
worker, which is how a worker's DAgger beta or teacher-only first episode follow the trainer.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, TransformedEnv

from torchrl_upms.aggregation import AggregatedDataset
from torchrl_upms.metrics import EpisodeTally
from torchrl_upms.mix_policy import MixPolicyBase

MAX_FRAMES_PER_BATCH = 16384
BACKENDS = ("direct", "process", "ray")


def _chunk_steps(horizon: int, num_envs: int, max_frames: int) -> int:
    """The largest divisor of ``horizon`` with ``num_envs * steps <= max_frames``."""
    best = 1
    for steps in range(1, horizon + 1):
        if horizon % steps == 0 and steps * num_envs <= max_frames:
            best = steps
    return best


def find_start_pose_env(env: EnvBase):
    """The env (or base env under transforms) that has ``set_start_poses``, or None.

    Looks at classes, not instances: batched envs forward unknown attributes to their workers.
    """
    while env is not None:
        if callable(getattr(type(env), "set_start_poses", None)):
            return env
        env = env.base_env if isinstance(env, TransformedEnv) else None
    return None


def resolve_backend(backend: str, env: Any, num_collectors: int | None) -> int:
    """Checks a backend choice against the env argument; returns the number of collectors
    (1 for ``"direct"``, ``num_collectors`` or 2 for the others).

    Raises:
        ValueError: an unknown backend, or fewer than 1 collector.
        TypeError: an env instance for ``"process"``/``"ray"`` (they need a factory).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is not one of {BACKENDS}.")
    if backend == "direct":
        return 1
    if isinstance(env, EnvBase):
        raise TypeError(
            f"backend={backend!r} needs an env factory (a callable defined in an importable "
            f"module, made again in every worker), got an env instance ({type(env).__name__})."
        )
    workers = int(num_collectors or 2)
    if workers < 1:
        raise ValueError(f"num_collectors must be >= 1, got {num_collectors}.")
    return workers


class RationalSamplingCollector:
    """Runs the interactive-learning episode protocol with a mixing policy.

    Args:
        env: a TorchRL env (batched or not), or a callable making one. The ``"process"`` and
            ``"ray"`` backends need the callable, defined in an importable module (workers
            unpickle it); every worker makes its own env with it.
        policy: a :class:`~torchrl_upms.mix_policy.MixPolicyBase` (told the episode index and
            horizon before each episode) or any policy module.
        horizon: steps per episode.
        max_frames_per_batch: batches hold at most this many frames (an episode of
            ``horizon`` steps is split into equal chunks that divide it).
        backend: ``"direct"`` (one ``Collector`` in this process), ``"process"`` or ``"ray"``
            (TorchRL's multi-process and Ray collectors, synchronous).
        num_collectors: workers of the ``"process"``/``"ray"`` backends (default 2).
        backend_options: passed to TorchRL's collector as ``backend_options`` (e.g. Ray's
            ``remote_configs`` or ``ray_init_config``).
        seed: seeds the collector's envs (TorchRL's ``set_seed``: each worker gets its own
            seed derived from it); None leaves them as made.
        local_env: with ``"process"``/``"ray"``, an env made by the same factory, read for the
            batch size and specs (saves making one here); never stepped.
        collector_kwargs: extra arguments of ``torchrl.collectors.Collector``.

    Explicit start poses (``start_poses`` of :meth:`episode`) need the direct backend: with
    workers, every env draws its start poses from its own seeded generator.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_upms import RationalMixPolicy, teacher_state_primer
        >>> from torchrl_upms.envs.lane_following import LaneFollowingEnv
        >>> from torchrl_upms.envs.teachers import PurePursuitTeacher
        >>> from torchrl_upms.models import make_state_learner
        >>> env = TransformedEnv(LaneFollowingEnv("udem1", num_envs=4, obs="state", seed=0),
        ...                      teacher_state_primer())
        >>> policy = RationalMixPolicy(PurePursuitTeacher(env.base_env.map),
        ...                            make_state_learner(7), teacher_first_episode=True)
        >>> collector = RationalSamplingCollector(env, policy, horizon=64)
        >>> metrics = collector.run_episode(0)  # episode 0: the teacher drives
        >>> metrics["interventions"], metrics["safety_violations"]
        (256, 0)
        >>> collector.shutdown()
    """

    def __init__(
        self,
        env: EnvBase | Callable[[], EnvBase],
        policy: Any,
        *,
        horizon: int,
        max_frames_per_batch: int = MAX_FRAMES_PER_BATCH,
        backend: str = "direct",
        num_collectors: int | None = None,
        backend_options: dict | None = None,
        seed: int | None = None,
        local_env: EnvBase | None = None,
        collector_kwargs: dict | None = None,
    ) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}.")
        workers = resolve_backend(backend, env, num_collectors)
        remote = backend != "direct"
        if not remote and (num_collectors not in (None, 1) or backend_options):
            raise ValueError(
                "num_collectors and backend_options need backend='process' or 'ray', "
                f"got backend={backend!r}."
            )
        self.backend = backend
        self.num_collectors = workers
        # With workers this local env only tells the batch size and specs; it is never stepped.
        if isinstance(env, EnvBase):
            local_env = env
        self._owns_env = local_env is None
        self.env = local_env if local_env is not None else env()
        self.policy = policy
        self.horizon = int(horizon)
        self.envs_per_collector = max(1, self.env.batch_size.numel())
        self.num_envs = self.envs_per_collector * self.num_collectors
        self.steps_per_batch = _chunk_steps(self.horizon, self.num_envs, max_frames_per_batch)
        kwargs = {"auto_register_policy_transforms": False, **(collector_kwargs or {})}
        if isinstance(policy, MixPolicyBase):  # the collector calls it once at init
            policy.set_episode(0, self.horizon)
        if backend == "ray":  # the per-actor collectors take the Collector arguments
            kwargs = {"collector_kwargs": kwargs}
        if remote:
            kwargs.update(
                backend=backend,
                num_collectors=self.num_collectors,
                sync=True,
                backend_options=dict(backend_options or {}),
            )
        frames = self.num_envs * self.steps_per_batch
        self.collector = Collector(
            env if remote else self.env,
            policy,
            frames_per_batch=frames,
            # RayCollector reads -1 as "no frames", not "endless": a huge multiple of the batch
            total_frames=frames * (sys.maxsize // frames) if remote else -1,
            **kwargs,
        )
        if seed is not None:
            self.collector.set_seed(int(seed))
        self._start_env = None if remote else find_start_pose_env(self.env)

    def episode(
        self, episode: int, start_poses: torch.Tensor | None = None
    ) -> Iterator[TensorDictBase]:
        """Resets every env (at ``start_poses`` if given) and yields the episode's batches."""
        if isinstance(self.policy, MixPolicyBase):
            self.policy.set_episode(episode, self.horizon)
        if start_poses is not None:
            if self._start_env is None:
                raise ValueError(
                    f"start_poses were given but {type(self.env).__name__} has no "
                    "set_start_poses() reachable with backend="
                    f"{self.backend!r}; pass start_poses=None (workers' envs draw their own)."
                )
            self._start_env.set_start_poses(start_poses)
        if self.backend != "direct":
            self.collector.update_policy_weights_()
        self._reset_envs()
        for _ in range(self.horizon // self.steps_per_batch):
            batch = self.collector.next()
            if batch is None:
                raise RuntimeError(f"The {self.backend!r} collector stopped mid-episode.")
            yield batch

    def _reset_envs(self) -> None:
        if self.backend == "ray":  # RayCollector has no reset(): reset every actor's collector
            import ray

            ray.get([worker.reset.remote() for worker in self.collector.remote_collectors])
        else:
            self.collector.reset()

    def run_episode(
        self,
        episode: int,
        dataset: AggregatedDataset | None = None,
        start_poses: torch.Tensor | None = None,
        on_batch: Callable[[TensorDictBase], None] | None = None,
    ) -> dict:
        """One episode: aggregates every batch into ``dataset``; returns its metrics."""
        tally = EpisodeTally()
        added = 0
        for batch in self.episode(episode, start_poses):
            tally.add(batch)
            if dataset is not None:
                added += dataset.extend(batch, episode)
            if on_batch is not None:
                on_batch(batch)
        metrics = tally.result()
        metrics["rows_added"] = added
        metrics["num_envs"] = self.num_envs
        return metrics

    def shutdown(self) -> None:
        """Stops the collector and its workers (an env passed as an instance stays open)."""
        if self.backend == "direct":
            self.collector.shutdown(close_env=False)
        else:
            self.collector.shutdown()
        if self._owns_env and not self.env.is_closed:
            self.env.close()
