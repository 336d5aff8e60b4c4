"""EpisodeReturns: the returns of the episodes inside a stretch of steps, counted per episode.

A training episode of the protocol (``horizon`` steps) and an evaluation (``eval_horizon``
steps) can hold several of an env's own episodes: a gymnasium env that terminates (a crash, a
landing) or truncates (its time limit) is reset and goes on. Summing the reward over the
stretch adds those episodes up. :class:`EpisodeReturns` splits it at every ``done`` instead,
vectorised over robots and time (no Python loop over either):

* ``episodes``: the episodes that ended inside the stretch (``done``: terminated, or truncated
  by the env's own time limit) and ``episode_return``, their mean return (None when none
  ended);
* ``cut_episodes`` and ``cut_return``: the episodes still running when the stretch ended (cut
  by the horizon, not by the env), each counted once with its return so far;
* ``successes`` and ``success_rate``: where the env writes ``"success"`` (true on the step an
  episode ends well: a landing, a pole balanced to the time limit), how many of the ended
  episodes did, and their share (None where the env has no such key, or none ended).

An env that never ends an episode (the lane env respawns) gives ``episodes = 0`` and one cut
episode per robot whose return is the stretch's sum.

Examples:
    >>> import torch
    >>> returns = EpisodeReturns()
    >>> reward = torch.tensor([[1.0, 1.0, 1.0, 5.0, 1.0]])  # one robot, five steps
    >>> done = torch.tensor([[False, False, True, False, False]])
    >>> returns.add(reward, done)
    >>> out = returns.result()
    >>> out["episodes"], out["episode_return"], out["cut_episodes"], out["cut_return"]
    (1, 3.0, 1, 6.0)
"""

from __future__ import annotations

import torch


def running_returns(reward: torch.Tensor, done: torch.Tensor, start: torch.Tensor) -> torch.Tensor:
    """``[R, T]``: at every step, the return so far of the episode it belongs to (its reward
    included), given ``start`` ``[R]``, the return carried in from before the stretch."""
    steps = reward.shape[-1]
    total = start.unsqueeze(-1) + reward.cumsum(-1)  # [R, T] from the carried-in start
    t = torch.arange(steps, device=reward.device).expand_as(reward)
    last_end = torch.where(done, t, torch.full_like(t, -1)).cummax(-1).values  # <= t
    before = torch.cat([torch.full_like(last_end[:, :1], -1), last_end[:, :-1]], -1)  # < t
    base = torch.gather(total, -1, before.clamp_min(0))
    return total - torch.where(before >= 0, base, torch.zeros_like(base))


class EpisodeReturns:
    """Accumulates the episodes of a stretch of steps, chunk after chunk (see the module
    docstring). Chunks are ``[R, T]`` (robots, steps), in time order, the same robots each."""

    def __init__(self) -> None:
        self.ended: list[torch.Tensor] = []
        self.successes = 0
        self.has_success = True
        self.carry: torch.Tensor | None = None  # [R]: the running episode's return so far
        self.running: torch.Tensor | None = None  # [R]: a running episode holds >= 1 step

    def add(
        self, reward: torch.Tensor, done: torch.Tensor, success: torch.Tensor | None = None
    ) -> None:
        """Adds a chunk: ``reward``, ``done`` and (where the env writes it) ``success``, each
        ``[R, T]`` (a trailing dim of 1 is dropped)."""
        reward = reward.reshape(done.shape[0], -1).float()
        done = done.reshape(reward.shape).bool()
        rows = reward.shape[0]
        if self.carry is None or self.running is None:
            self.carry = torch.zeros(rows, device=reward.device)
            self.running = torch.zeros(rows, dtype=torch.bool, device=reward.device)
        so_far = running_returns(reward, done, self.carry)
        self.ended.append(so_far[done])
        if success is None:
            self.has_success = False
        else:
            self.successes += int((success.reshape(reward.shape).bool() & done).sum())
        self.carry = torch.where(done[:, -1], torch.zeros_like(self.carry), so_far[:, -1])
        self.running = ~done[:, -1]

    def result(self) -> dict[str, float | int | None]:
        """The counts and means of the module docstring."""
        ended = torch.cat(self.ended) if self.ended else torch.zeros(0)
        count = int(ended.numel())
        cut = 0 if self.running is None else int(self.running.sum())
        cut_return = None
        if cut and self.carry is not None and self.running is not None:
            cut_return = float(self.carry[self.running].mean())
        success_rate = None
        if self.has_success and count:
            success_rate = self.successes / count
        return {
            "episodes": count,
            "episode_return": float(ended.mean()) if count else None,
            "cut_episodes": cut,
            "cut_return": cut_return,
            "successes": self.successes if self.has_success else None,
            "success_rate": success_rate,
        }
