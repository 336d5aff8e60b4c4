"""Real-time pacing: an env that steps no faster than its frame rate, for a person in the loop.

:class:`RealTimePacing` is a TorchRL transform: after every step it sleeps until the step's
deadline (``1 / frame_rate`` after the previous one). A late step moves the clock on instead of
rushing the next ones (no bursts after a pause or a slow training phase); a reset restarts
the clock. It records every step's period, so the drift a run had can be reported.

Examples:
    >>> from torchrl.envs import GymEnv, TransformedEnv
    >>> env = TransformedEnv(GymEnv("Pendulum-v1"), RealTimePacing(100.0))
    >>> _ = env.rollout(20)
    >>> pacing = env.transform
    >>> len(pacing.periods), pacing.drift()["target_period_s"]
    (19, 0.01)
"""

from __future__ import annotations

import time

from tensordict import TensorDictBase
from torchrl.envs import EnvBase, Transform, TransformedEnv

from torchrl_upms._utils.compat import wrapped_env
from torchrl_upms.checks import check_positive


def env_frame_rate(env: EnvBase) -> float | None:
    """The env's steps per second: a ``frame_rate`` attribute of the env or of the env under
    its transforms, or a wrapped gymnasium env's ``metadata["render_fps"]``; None if unknown.

    Examples:
        >>> from torchrl.envs import GymEnv
        >>> env_frame_rate(GymEnv("Pendulum-v1"))
        30.0
    """
    while env is not None:
        rate = vars(env).get("frame_rate") if hasattr(env, "__dict__") else None
        if rate is None:
            gym_env = wrapped_env(env)
            metadata = getattr(gym_env, "metadata", None) or {}
            rate = metadata.get("render_fps")
        if rate is not None:
            return float(rate)
        env = env.base_env if isinstance(env, TransformedEnv) else None
    return None


class RealTimePacing(Transform):
    """Holds an env's steps to ``frame_rate`` per second of wall time.

    Args:
        frame_rate: steps per second (finite, > 0).
    """

    def __init__(self, frame_rate: float) -> None:
        check_positive("frame_rate", frame_rate)
        super().__init__(in_keys=[], out_keys=[])
        self.frame_rate = float(frame_rate)
        self.period = 1.0 / self.frame_rate
        self.periods: list[float] = []  # wall seconds between consecutive step ends
        self._deadline: float | None = None
        self._last: float | None = None

    def restart(self) -> None:
        """Restarts the clock (the next step is not compared with the previous one)."""
        self._deadline = self._last = None

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self.restart()
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        now = time.perf_counter()
        if self._deadline is None:
            self._deadline = now
        self._deadline += self.period
        if self._deadline > now:
            time.sleep(self._deadline - now)
        else:  # late: move the clock on rather than rush the next steps
            self._deadline = now
        end = time.perf_counter()
        if self._last is not None:
            self.periods.append(end - self._last)
        self._last = end
        return next_tensordict

    def drift(self) -> dict[str, float]:
        """The measured periods against the target: mean, worst, and the share of late steps
        (more than 10% over the period)."""
        if not self.periods:
            return {"steps": 0}
        n = len(self.periods)
        late = sum(p > 1.1 * self.period for p in self.periods)
        return {
            "steps": n,
            "target_period_s": self.period,
            "mean_period_s": sum(self.periods) / n,
            "max_period_s": max(self.periods),
            "late_share": late / n,
        }
