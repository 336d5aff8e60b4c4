"""Building the lane-following env and its teacher by kind: the built-in env or the simulator.

Examples:
    >>> env = make_env("lane", "loop_empty", num_envs=2, obs="state", seed=0)
    >>> env.batch_size, type(make_teacher("lane", "loop_empty")).__name__
    (torch.Size([2]), 'PurePursuitTeacher')
"""

from __future__ import annotations

from torchrl.envs import EnvBase, TransformedEnv

from torchrl_upms.envs.lane_following import LaneFollowingEnv
from torchrl_upms.envs.teachers import PurePursuitTeacher
from torchrl_upms.teachers import teacher_state_primer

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


def make_primed_env(
    kind: str = "lane",
    map_name: str = "udem1",
    *,
    num_envs: int = 1,
    obs: str = "camera",
    seed: int | None = None,
) -> TransformedEnv:
    """:func:`make_env` with :func:`~torchrl_upms.teachers.teacher_state_primer` appended: what
    a sticky teacher needs. A module-level factory for the process and Ray backends (give it
    its arguments with ``functools.partial``).

    Examples:
        >>> import functools
        >>> factory = functools.partial(make_primed_env, num_envs=2, obs="state", seed=0)
        >>> factory().reset()["teacher", "in_control"].shape
        torch.Size([2, 1])
    """
    env = make_env(kind, map_name, num_envs=num_envs, obs=obs, seed=seed)
    return TransformedEnv(env, teacher_state_primer())
