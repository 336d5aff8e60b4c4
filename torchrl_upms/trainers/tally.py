"""The paper's safety metrics of one episode, tallied over its batches.

* interventions: steps where the teacher was queried (gave its action);
* safety violations: out-of-bounds events (``("next", "out_of_bounds")``);
* penalties: steps with ``("next", "penalty")`` (opposite lane or wrong direction);
* reward: the reward summed over every step of every env (all the env's own episodes within
  the protocol's episode added up);
* episodes, episode_return: the env's own episodes that ended (``done``) within the protocol's
  episode, all envs, and their mean return; cut_episodes, cut_return: those still running
  when it ended, and their mean return so far; success_rate: the share of ended episodes that
  ended with ``("next", "safety", "success")``, None where the env writes none
  (:class:`~torchrl_upms.collectors.episode_returns.EpisodeReturns`).

An env that does not write ``"penalty"`` or ``"out_of_bounds"`` gets ``None`` for those
metrics (unavailable, not zero). A fleet run (:mod:`~torchrl_upms.fleet`) adds the fleet's
metrics (:class:`~torchrl_upms.fleet.metrics.FleetTally`); a robot idling for its hard reset
counts as no source's step.
"""

from __future__ import annotations

from collections.abc import Iterable

from tensordict import TensorDictBase

from torchrl_upms import keys
from torchrl_upms.collectors.episode_returns import EpisodeReturns
from torchrl_upms.collectors.evaluation import EPISODE_KEYS as RETURN_METRICS
from torchrl_upms.fleet.metrics import FleetTally

EPISODE_METRICS = (
    "interventions",
    "safety_violations",
    "penalties",
    "teacher_steps",
    "learner_steps",
    "explorer_steps",
    "reward",
    "frames",
)


class EpisodeTally:
    """Accumulates the per-episode metrics over the batches of one episode.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> tally = EpisodeTally()
        >>> tally.add(TensorDict({
        ...     ("teacher", "queried"): torch.tensor([[True], [False]]),
        ...     ("mix", "source"): torch.tensor([[0], [1]]),
        ...     ("next", "reward"): torch.ones(2, 1),
        ... }, [2]))
        >>> result = tally.result()
        >>> result["interventions"], result["penalties"]
        (1, None)
    """

    def __init__(self, fleet: FleetTally | None = None) -> None:
        self.totals: dict[str, float | int] = {name: 0 for name in EPISODE_METRICS}
        self.totals["reward"] = 0.0
        self._available = {"safety_violations": True, "penalties": True}
        self.fleet = fleet
        self.returns = EpisodeReturns()
        self._has_returns = True

    @classmethod
    def over(cls, batches: Iterable[TensorDictBase]) -> dict[str, float | int | None]:
        """The metrics of an episode's ``batches`` (e.g. ``collector.episode(i)``)."""
        tally = cls()
        for batch in batches:
            tally.add(batch)
        return tally.result()

    def add(self, batch: TensorDictBase) -> None:
        present = set(batch.keys(True, True))
        t = self.totals
        t["frames"] += batch.numel()
        t["interventions"] += int(batch.get(keys.TEACHER_QUERIED).sum())
        source = batch.get(keys.MIX_SOURCE)
        if self.fleet is not None:
            self.fleet.add(batch)
            source = source.masked_fill(batch.get(keys.FLEET_IDLE), -1)
        t["teacher_steps"] += int((source == keys.SOURCE_TEACHER).sum())
        t["learner_steps"] += int((source == keys.SOURCE_LEARNER).sum())
        t["explorer_steps"] += int((source == keys.SOURCE_EXPLORER).sum())
        reward, done = keys.next_key(keys.REWARD), keys.next_key(keys.DONE)
        if reward in present:
            t["reward"] += float(batch.get(reward).sum())
        if reward in present and done in present and batch.ndim >= 1:
            steps = batch.batch_size[-1]  # [*env batch, T]
            success = keys.next_key(keys.SUCCESS)
            self.returns.add(
                batch.get(reward).reshape(-1, steps),
                batch.get(done).reshape(-1, steps),
                batch.get(success).reshape(-1, steps) if success in present else None,
            )
        else:
            self._has_returns = False
        for name, key in (("safety_violations", keys.OUT_OF_BOUNDS), ("penalties", keys.PENALTY)):
            nkey = keys.next_key(key)
            if nkey in present and self._available[name]:
                t[name] += int(batch.get(nkey).sum())
            else:
                self._available[name] = False

    def result(self) -> dict[str, float | int | None]:
        out: dict[str, float | int | None] = dict(self.totals)
        for name, ok in self._available.items():
            if not ok:
                out[name] = None
        returns = self.returns.result()
        for name in RETURN_METRICS:
            out[name] = returns[name] if self._has_returns else None
        if self.fleet is not None:
            out.update(self.fleet.result())
        return out
