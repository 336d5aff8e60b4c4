"""Building the lane-following env and its teacher by kind: the built-in env or the simulator.

Examples:
    >>> env = make_env("lane", "loop_empty", num_envs=2, obs="state", seed=0)
    >>> env.batch_size, type(make_teacher("lane", "loop_empty")).__name__
    (torch.Size([2]), 'PurePursuitTeacher')
"""

from __future__ import annotations

from torchrl.envs import EnvBase

from torchrl_upms.envs.lane_following import LaneFollowingEnv
from torchrl_upms.envs.teachers import PurePursuitTeacher

ENV_KINDS = ("lane", "duckietown")


def _check(kind: str) -> None:
    if kind not in ENV_KINDS:
        raise ValueError(f"Unknown env kind {kind!r}; choose one of {ENV_KINDS}.")


def make_env(
    kind: str, map_name: str, *, num_envs: int = 1, obs: str = "camera", seed: int | None = None
) -> EnvBase:
    """``LaneFollowingEnv`` (``"lane"``) or the real simulator (``"duckietown"``, camera only;
    several simulators in a ``SerialEnv``)."""
    _check(kind)
    if kind == "duckietown":
        if obs != "camera":
            raise ValueError(f"obs={obs!r}: the Duckietown simulator only has a camera.")
        try:
            import gym_duckietown  # noqa: F401
        except ImportError as err:
            raise ImportError(
                "kind='duckietown' needs the Duckietown simulator: install the duckietown extra "
                "in a venv of its own (it pins numpy < 2), see the README."
            ) from err
        from torchrl_upms.envs.duckietown import make_duckietown_env

        return make_duckietown_env(map_name, seed=seed, num_envs=num_envs)
    return LaneFollowingEnv(map_name, num_envs=num_envs, obs=obs, seed=seed)


def make_teacher(kind: str, map_name: str) -> PurePursuitTeacher:
    """The pure-pursuit teacher, with the simulator's measured scales for ``"duckietown"``."""
    _check(kind)
    if kind == "duckietown":
        from torchrl_upms.envs.duckietown import make_duckietown_teacher

        return make_duckietown_teacher(map_name)
    return PurePursuitTeacher(map_name)
