"""RationalSamplingCollector: episodes of a mixing policy through a TorchRL ``Collector``.

The per-step choice (UA-RPM / UA-RS, or a baseline's rule) lives in the policy; this
collector runs the episode protocol around it: every episode starts with a reset of every env
at the episode's start poses (when the env supports scheduled start poses), lasts ``horizon``
steps, hands every batch to the aggregated dataset and tallies the episode's metrics.

It works with any TorchRL env whose batches carry what the policy and the label rule read;
``"penalty"`` and ``"out_of_bounds"`` are optional (their metrics are then ``None``).
"""

from __future__ import annotations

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


class RationalSamplingCollector:
    """Runs the interactive-learning episode protocol with a mixing policy.

    Args:
        env: a TorchRL env (batched or not), or a callable making one.
        policy: a :class:`~torchrl_upms.mix_policy.MixPolicyBase` (told the episode index and
            horizon before each episode) or any policy module.
        horizon: steps per episode.
        max_frames_per_batch: batches hold at most this many frames (an episode of
            ``horizon`` steps is split into equal chunks that divide it).
        collector_kwargs: extra arguments of ``torchrl.collectors.Collector``.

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
        collector_kwargs: dict | None = None,
    ) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}.")
        self.env = env() if not isinstance(env, EnvBase) else env
        self.policy = policy
        self.horizon = int(horizon)
        self.num_envs = max(1, self.env.batch_size.numel())
        self.steps_per_batch = _chunk_steps(self.horizon, self.num_envs, max_frames_per_batch)
        kwargs = {"auto_register_policy_transforms": False, **(collector_kwargs or {})}
        if isinstance(policy, MixPolicyBase):  # the collector calls it once at init
            policy.set_episode(0, self.horizon)
        self.collector = Collector(
            self.env,
            policy,
            frames_per_batch=self.num_envs * self.steps_per_batch,
            total_frames=-1,
            **kwargs,
        )
        self._start_env = find_start_pose_env(self.env)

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
                    "set_start_poses(); pass start_poses=None for this env."
                )
            self._start_env.set_start_poses(start_poses)
        self.collector.reset()
        for _ in range(self.horizon // self.steps_per_batch):
            yield self.collector.next()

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
        """Stops the underlying collector (the env is left open for the caller)."""
        self.collector.shutdown(close_env=False)
