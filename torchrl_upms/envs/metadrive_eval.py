"""The protocol's test: a policy alone on MetaDrive's unseen maps, one episode a map.

HACO and PVP test on the 50 maps from scenario seed 1000 (the ``"test"`` split of
:mod:`~torchrl_upms.envs.metadrive`), horizon 1500 (EGPO on its own: 50 maps from seed 500,
horizon 1000, not run here), and report the success rate (the car
arrives: MetaDrive's ``arrive_dest``) and the episodic cost (the native cost summed over the
episode). Here every map is driven once, in order, until the episode ends (arrived, off the
route, or the horizon), by the policy alone, deterministic, in eval mode; the maps are split
over worker processes (MetaDrive allows one engine a process), each with one torch thread.

Examples:
    >>> from torchrl_upms.envs.metadrive_expert import make_metadrive_teacher
    >>> expert = make_metadrive_teacher(always=True)
    >>> rows = drive_maps(expert, [1000], action_key=("teacher", "action"), horizon=30)
    >>> rows[0]["map"], rows[0]["steps"], rows[0]["success"]  # 30 steps: not there yet
    (1000, 30, False)
    >>> summary = summarize(rows)
    >>> summary["maps"], summary["success_rate"]
    (1, 0.0)
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
import torch
from tensordict import NestedKey, TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_upms import keys
from torchrl_upms.checks import check_int
from torchrl_upms.envs.metadrive import SPLITS, make_metadrive_gym_env


def split_maps(split: str = "test", num_maps: int | None = None) -> list[int]:
    """The scenario seeds of ``split``'s first ``num_maps`` maps (all of them by default).

    Examples:
        >>> split_maps("test", 3)
        [1000, 1001, 1002]
    """
    first, count, _ = SPLITS[split]
    num_maps = count if num_maps is None else check_int("num_maps", num_maps, low=1, high=count)
    return list(range(first, first + num_maps))


@torch.no_grad()
def drive_maps(
    actor: TensorDictModuleBase,
    maps: Sequence[int],
    *,
    split: str = "test",
    action_key: NestedKey = keys.LEARNER_ACTION,
    horizon: int | None = None,
    env_config: Mapping[str, Any] | None = None,
) -> list[dict]:
    """``actor`` alone on each map of ``maps`` (scenario seeds of ``split``), in this process.

    Args:
        actor: reads ``"observation"`` ``[1, 275]`` and writes ``action_key`` ``[1, 2]``.
        maps: scenario seeds of ``split``.
        split: ``"test"`` or ``"train"``.
        action_key: the action ``actor`` writes (the teacher's own score:
            ``("teacher", "action")`` with a teacher made with ``always=True``).
        horizon: steps at most per episode (default: the split's, 1500).
        env_config: more arguments of the env
            (:func:`~torchrl_upms.envs.metadrive.make_metadrive_gym_env`), e.g.
            ``{"static_traffic_object": False}``; default none (the protocol's).

    Returns:
        One row a map: ``map``, ``steps``, ``success`` (arrived), ``cost`` (native, summed),
        ``route_completion`` (at the end), and the episode's ``out_of_road``,
        ``crash_vehicle`` and ``crash_object`` steps.
    """
    env = make_metadrive_gym_env(split, horizon=horizon, **dict(env_config or {}))
    was_training = actor.training
    actor.eval()
    rows = []
    try:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for scenario in maps:
                obs, _ = env.reset(options={"scenario": int(scenario)})
                row = dict(map=int(scenario), steps=0, success=False, cost=0.0)
                row.update(route_completion=0.0, out_of_road=0, crash_vehicle=0, crash_object=0)
                done = False
                while not done:
                    td = TensorDict({keys.OBSERVATION: torch.from_numpy(obs["observation"])[None]})
                    td.batch_size = [1]
                    action = actor(td).get(action_key)[0].numpy()
                    obs, _, terminated, truncated, info = env.step(action)
                    done = bool(terminated or truncated)
                    row["steps"] += 1
                    row["cost"] += float(info.get("cost", 0.0))
                    for name in ("out_of_road", "crash_vehicle", "crash_object"):
                        row[name] += int(bool(info.get(name, False)))
                    row["success"] = bool(info.get("arrive_dest", False))
                    row["route_completion"] = float(info.get("route_completion", 0.0))
                rows.append(row)
    finally:
        env.close()
        actor.train(was_training)
    return rows


def _drive_in_worker(actor, maps, split, action_key, horizon, env_config) -> list[dict]:
    torch.set_num_threads(1)
    return drive_maps(
        actor, maps, split=split, action_key=action_key, horizon=horizon, env_config=env_config
    )


def evaluate_on_maps(
    actor: TensorDictModuleBase,
    *,
    split: str = "test",
    num_maps: int | None = None,
    workers: int = 2,
    action_key: NestedKey = keys.LEARNER_ACTION,
    horizon: int | None = None,
    env_config: Mapping[str, Any] | None = None,
) -> list[dict]:
    """:func:`drive_maps` over ``split``'s first ``num_maps`` maps, in ``workers`` processes.

    The maps go round-robin to the workers (spawned: no MetaDrive engine of this process is
    inherited); ``actor`` is pickled to each. The rows come back in map order. A map's episode
    is not independent of the maps its worker drove before it: MetaDrive's engine carries
    state across resets (the expert's map 1013 costs 1,289 over 1,500 steps driven first in a
    fresh process, 51 over 517 right after map 1011), so the rows depend on ``workers`` and
    are reproducible in their totals, not bit for bit (``benchmarks/results/metadrive.md``,
    "Same seed, same counts; the test maps are not bit-reproducible"). ``env_config``: as in
    :func:`drive_maps`.
    """
    maps = split_maps(split, num_maps)
    workers = min(check_int("workers", workers, low=1), len(maps))
    shares = [maps[i::workers] for i in range(workers)]
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [
            pool.submit(_drive_in_worker, actor, share, split, action_key, horizon, env_config)
            for share in shares
        ]
        rows = [row for future in futures for row in future.result()]
    return sorted(rows, key=lambda row: row["map"])


def summarize(rows: Sequence[dict]) -> dict[str, float]:
    """The protocol's numbers from :func:`drive_maps` rows: ``success_rate``,
    ``episodic_cost`` (mean), ``route_completion`` (mean), ``steps`` (mean), ``maps``, and
    the mean ``out_of_road`` / ``crash_vehicle`` / ``crash_object`` steps an episode."""
    if not rows:
        raise ValueError("summarize(rows=[]): no episode to summarize.")
    mean = {name: float(np.mean([r[name] for r in rows])) for name in rows[0] if name != "map"}
    return dict(
        maps=len(rows),
        success_rate=mean["success"],
        episodic_cost=mean["cost"],
        route_completion=mean["route_completion"],
        steps=mean["steps"],
        out_of_road=mean["out_of_road"],
        crash_vehicle=mean["crash_vehicle"],
        crash_object=mean["crash_object"],
    )
