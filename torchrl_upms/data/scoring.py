"""A saved learner scored on an env recipe: the evaluation a run's ``config.json`` records.

The recorded evaluation is ``{"env": recipe, "horizon": int, "seeds": [int, ...],
"metrics": recipe or None}``: the learner alone is scored from each seed's held-out starts
(:class:`~torchrl_upms.collectors.evaluation.Evaluation`: start poses drawn with the seed, or
``env.set_seed(seed)``) and the scores are averaged over the seeds. Env and metrics factories
are restricted to :data:`ENV_FACTORIES` and :data:`METRICS_FACTORIES` (or ``factories=``); a
run written before the lane's metrics factory moved to the envs names it by its old path
(:data:`MOVED`), read as the new one.

Examples:
    >>> from torchrl_upms.data.recipes import recipe
    >>> from torchrl_upms.modules.models import make_state_learner
    >>> evaluation = {
    ...     "env": recipe("torchrl_upms.envs.make.make_env", kind="lane", map_name="loop_empty",
    ...                   num_envs=2, obs="state", seed=0),
    ...     "horizon": 8, "seeds": [100_000],
    ...     "metrics": recipe("torchrl_upms.envs.make.make_lane_metrics", map_name="loop_empty")}
    >>> scores = score(make_state_learner(7).eval(), evaluation)
    >>> sorted(scores)[:3]
    ['eval_laps', 'eval_mean_abs_dist', 'eval_out_of_bounds']
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from torch import nn

from torchrl_upms.collectors.evaluation import Evaluation
from torchrl_upms.data.recipes import build
from torchrl_upms.record.reports import EPISODE_COLUMNS, ended_episodes

ENV_FACTORIES = (
    "torchrl_upms.envs.make.make_env",
    "torchrl_upms.envs.pendulum.make_pendulum_env",
    "torchrl_upms.envs.car_racing.make_car_racing_env",
    "torchrl_upms.envs.lunar_lander.make_lunar_lander_env",
    "torchrl_upms.envs.cart_pole.make_cart_pole_env",
)
METRICS_FACTORIES = ("torchrl_upms.envs.make.make_lane_metrics",)
# Factories that moved, by their old dotted names (runs written before name them so).
MOVED = {"torchrl_upms.cli.scoring.lane_metrics": "torchrl_upms.envs.make.make_lane_metrics"}


def moved(recipe: Mapping[str, Any]) -> dict[str, Any]:
    """``recipe`` with a moved factory's new name (:data:`MOVED`)."""
    return {**recipe, "factory": MOVED.get(recipe["factory"], recipe["factory"])}


def _mean(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return None if len(known) < len(values) else sum(known) / len(known)


def score(
    learner: nn.Module,
    evaluation: Mapping[str, Any],
    *,
    factories: Mapping[str, Callable] | None = None,
    horizon: int | None = None,
    seeds: list[int] | None = None,
    **env_overrides: Any,
) -> dict[str, float | None]:
    """The mean of the evaluation's scores over its seeds; the per-episode scores
    (``eval_episodes``, ``eval_episode_return``...) where an episode of the env's own ended, as
    the run's ``metrics.csv`` writes them.

    Args:
        learner: writes ``("learner", "action")``.
        evaluation: the recorded evaluation (see the module's docs).
        factories: env or metrics factories of your own, by their dotted names.
        horizon, seeds: replace the recorded ones.
        env_overrides: replace arguments of the env recipe (e.g. ``num_envs=8``).
    """
    missing = {"env", "horizon", "seeds"} - set(evaluation)
    if missing:
        raise ValueError(f"The evaluation {dict(evaluation)} lacks {sorted(missing)}.")
    env = build(evaluation["env"], ENV_FACTORIES, factories, **env_overrides)
    spec = evaluation.get("metrics")
    metrics = None if spec is None else build(moved(spec), METRICS_FACTORIES, factories)
    horizon = evaluation["horizon"] if horizon is None else horizon
    seeds = list(evaluation["seeds"] if seeds is None else seeds)
    if not seeds:
        raise ValueError("score(seeds=[]): give at least one evaluation seed.")
    runs = [Evaluation(env, horizon, int(seed), metrics=metrics)(learner) for seed in seeds]
    env.close()
    names = list(runs[0])
    if not ended_episodes(runs):  # as metrics.csv writes them
        names = [n for n in names if n not in EPISODE_COLUMNS]
    return {name: _mean([r[name] for r in runs]) for name in names}
