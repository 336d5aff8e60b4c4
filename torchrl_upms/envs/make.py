"""The lane-following envs and teachers by kind: the built-in env or the real simulator.

Every env comes with :func:`~torchrl_upms.modules.teachers.with_teacher_state` (what a sticky
teacher needs), and with TorchRL's ``StepCounter`` when ``max_steps`` is given. These are
module-level factories, so process and Ray workers can make them (arguments through
``functools.partial``).

Examples:
    >>> env = make_env("lane", "loop_empty", num_envs=2, obs="state", seed=0)
    >>> env.batch_size, type(make_teacher("lane", "loop_empty")).__name__
    (torch.Size([2]), 'PurePursuitTeacher')
    >>> env.reset()["teacher", "in_control"].shape
    torch.Size([2, 1])
"""

from __future__ import annotations

from torchrl.envs import StepCounter, TransformedEnv

from torchrl_upms.envs.lane.env import LaneFollowingEnv
from torchrl_upms.envs.lane.maps import load_map
from torchrl_upms.envs.lane.signals import LaneEvalMetrics
from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
from torchrl_upms.modules.teachers import with_teacher_state

ENV_KINDS = ("lane", "duckietown")


def _check(kind: str) -> None:
    if kind not in ENV_KINDS:
        raise ValueError(f"Unknown env kind {kind!r}; choose one of {ENV_KINDS}.")


def make_env(
    kind: str = "lane",
    map_name: str = "udem1",
    *,
    num_envs: int = 1,
    obs: str = "camera",
    seed: int | None = None,
    max_steps: int | None = None,
    compile_signals: bool = False,
) -> TransformedEnv:
    """``LaneFollowingEnv`` (``"lane"``) or the real simulator (``"duckietown"``, camera only;
    several simulators in a ``SerialEnv``), with the teacher's state primer.
    ``compile_signals`` is ``LaneFollowingEnv``'s (the built-in env only)."""
    _check(kind)
    if compile_signals and kind != "lane":
        raise ValueError(f"compile_signals=True is an option of the built-in env, not {kind!r}.")
    if kind == "duckietown":
        if obs != "camera":
            raise ValueError(f"obs={obs!r}: the Duckietown simulator only has a camera.")
        try:
            import gym_duckietown  # noqa: F401
        except ImportError as err:
            raise ImportError(
                "kind='duckietown' needs the Duckietown simulator: install the duckietown extra "
                "in a venv of its own (it pins numpy < 2), see docs/guides/scaling.md."
            ) from err
        from torchrl_upms.envs.duckietown import make_duckietown_env

        env = make_duckietown_env(map_name, seed=seed, num_envs=num_envs)
    else:
        env = LaneFollowingEnv(
            map_name, num_envs=num_envs, obs=obs, seed=seed, compile_signals=compile_signals
        )
    env = with_teacher_state(env)
    if max_steps is not None:
        env.append_transform(StepCounter(max_steps))
    return env


def make_lane_metrics(map_name: str = "udem1") -> LaneEvalMetrics:
    """The lane envs' evaluation extras (laps, lane error) on the map ``map_name``."""
    return LaneEvalMetrics(load_map(map_name))


def make_teacher(kind: str = "lane", map_name: str = "udem1") -> PurePursuitTeacher:
    """The pure-pursuit teacher, with the simulator's measured scales for ``"duckietown"``."""
    _check(kind)
    if kind == "duckietown":
        from torchrl_upms.envs.duckietown import make_duckietown_teacher

        return make_duckietown_teacher(map_name)
    return PurePursuitTeacher(map_name)
