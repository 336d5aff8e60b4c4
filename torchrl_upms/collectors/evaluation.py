"""The learner alone, deterministic, on ``env.rollout``: the safety metrics and the env's own.

Examples:
    >>> from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
    >>> from torchrl_upms import keys
    >>> out = evaluate(make_pendulum_teacher(), make_pendulum_env(), horizon=20, seed=0,
    ...                action_key=keys.TEACHER_ACTION)
    >>> out["eval_out_of_bounds"] is None, round(out["eval_return"]) < 0
    (True, True)
"""

from __future__ import annotations

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_upms import keys
from torchrl_upms.collectors.episode_returns import EpisodeReturns
from torchrl_upms.contracts import EvalMetricsFn, draw_start_poses, find_start_pose_env


class ActWith(TensorDictModuleBase):
    """Runs ``module`` and executes what it wrote under ``action_key``."""

    def __init__(self, module: TensorDictModuleBase, action_key: NestedKey) -> None:
        super().__init__()
        self.module, self.action_key = module, action_key
        self.in_keys = list(getattr(module, "in_keys", []))
        self.out_keys = [*getattr(module, "out_keys", []), keys.ACTION]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.module(tensordict)
        return tensordict.set(keys.ACTION, tensordict.get(self.action_key))


EPISODE_KEYS = ("episodes", "episode_return", "cut_episodes", "cut_return", "success_rate")


def episode_counts(rollout: TensorDictBase) -> dict[str, float | int | None]:
    """:class:`~torchrl_upms.collectors.episode_returns.EpisodeReturns` of a rollout
    ``[*B, T]`` (its ``("next", "reward")``, ``("next", "done")`` and, where the env writes
    it, ``("next", "success")``): the keys of :data:`EPISODE_KEYS`."""
    step = rollout.get("next")
    present = set(step.keys(True, True))
    steps = rollout.batch_size[-1]
    if keys.REWARD not in present or keys.DONE not in present:
        return {name: None for name in EPISODE_KEYS}
    returns = EpisodeReturns()
    success = step.get(keys.SUCCESS).reshape(-1, steps) if keys.SUCCESS in present else None
    returns.add(
        step.get(keys.REWARD).reshape(-1, steps), step.get(keys.DONE).reshape(-1, steps), success
    )
    result = returns.result()
    return {name: result[name] for name in EPISODE_KEYS}


def _per_robot_sum(step: TensorDictBase, key: NestedKey, robots: int) -> float | None:
    if key not in step.keys(True, True):
        return None
    return float(step.get(key).sum()) / robots


@torch.no_grad()
def evaluate(
    learner: TensorDictModuleBase,
    env: EnvBase,
    *,
    horizon: int = 512,
    start_poses: torch.Tensor | None = None,
    seed: int | None = None,
    action_key: NestedKey = keys.LEARNER_ACTION,
    metrics: EvalMetricsFn | None = None,
) -> dict[str, float | None]:
    """The learner alone, deterministic (eval mode), for ``horizon`` steps.

    Args:
        learner: writes ``action_key`` (a teacher module works too, with
            ``action_key=("teacher", "action")``: the teacher's own score on the same starts).
        env: the env (every env of its batch is one robot); with ``respawn="start"`` each
            out-of-bounds event is counted and the robot goes on from its start pose.
        horizon: steps (0: no step, every metric ``None``).
        start_poses: held-out start poses ``[num_envs, 3]`` (a
            :class:`~torchrl_upms.contracts.StartPoseEnv`).
        seed: ``env.set_seed(seed)`` before the reset: fixed evaluation starts for envs that
            draw their own (e.g. gymnasium envs).
        action_key: where ``learner`` writes the action to execute.
        metrics: the env's own extras from the rollout (e.g.
            :class:`~torchrl_upms.envs.lane.signals.LaneEvalMetrics`: laps, lane error).

    Returns:
        Per robot: ``eval_out_of_bounds`` (events), ``eval_penalties`` (steps) and
        ``eval_return`` (the reward summed over the whole horizon, across the env's own resets:
        the lane protocol's score), ``None`` where the env lacks the key. Per episode of the
        env's own (:class:`~torchrl_upms.collectors.episode_returns.EpisodeReturns`):
        ``eval_episodes`` (episodes that ended within the horizon, all robots),
        ``eval_episode_return`` (their mean return), ``eval_cut_episodes`` and
        ``eval_cut_return`` (those still running at the horizon, and their mean return so
        far) and ``eval_success_rate`` (the share of ended episodes whose last step wrote
        ``"success"``; None where the env writes none). Plus what ``metrics`` returns.
    """
    if not isinstance(horizon, int) or horizon < 0:
        raise ValueError(f"evaluate(horizon={horizon!r}): horizon must be an int >= 0.")
    if start_poses is not None:
        pose_env = find_start_pose_env(env)
        if pose_env is None:
            raise ValueError(
                f"start_poses given but {type(env).__name__} has no set_start_poses()."
            )
        pose_env.set_start_poses(start_poses)
    empty: dict[str, float | None] = {
        "eval_out_of_bounds": None,
        "eval_penalties": None,
        "eval_return": None,
        **{f"eval_{name}": None for name in EPISODE_KEYS},
    }
    if horizon == 0:
        return empty
    if seed is not None:
        env.set_seed(int(seed))
    was_training = learner.training
    learner.eval()
    try:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            rollout = env.rollout(horizon, ActWith(learner, action_key), break_when_any_done=False)
    finally:
        learner.train(was_training)
    step = rollout.get("next")
    robots = max(1, env.batch_size.numel())
    out = {
        "eval_out_of_bounds": _per_robot_sum(step, keys.OUT_OF_BOUNDS, robots),
        "eval_penalties": _per_robot_sum(step, keys.PENALTY, robots),
        "eval_return": _per_robot_sum(step, keys.REWARD, robots),
    }
    out.update({f"eval_{k}": v for k, v in episode_counts(rollout).items()})
    if metrics is not None:
        out.update(metrics(rollout, env))
    return out


class Evaluation:
    """The trainer's evaluation schedule: :func:`evaluate` on ``env`` every ``every`` episodes
    and after the last, always from the same held-out starts (start poses drawn with ``seed``
    for a :class:`~torchrl_upms.contracts.StartPoseEnv`, else ``env.set_seed(seed)``).

    Args:
        env: the evaluation env.
        horizon: steps of each evaluation.
        seed: the held-out starts' seed.
        every: evaluate after every ``every``-th episode.
        metrics: the env's own extras (:class:`~torchrl_upms.contracts.EvalMetricsFn`).
    """

    def __init__(
        self,
        env: EnvBase,
        horizon: int,
        seed: int,
        every: int = 1,
        metrics: EvalMetricsFn | None = None,
    ) -> None:
        self.env, self.horizon, self.seed, self.every = env, horizon, seed, every
        self.metrics = metrics

    def due(self, episode: int, last: bool) -> bool:
        """Whether to evaluate after ``episode``."""
        return last or (episode + 1) % self.every == 0

    def __call__(self, learner: TensorDictModuleBase) -> dict[str, float | None]:
        poses = draw_start_poses(self.env, self.seed)
        return evaluate(
            learner,
            self.env,
            horizon=self.horizon,
            start_poses=poses,
            seed=self.seed if poses is None else None,
            metrics=self.metrics,
        )
