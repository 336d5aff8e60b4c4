"""The fleet's metrics of one episode, tallied over its batches, and return on human effort.

Return on human effort (ROHE), as Fleet-DAgger defines it (Hoque et al., CoRL 2022, arXiv
2206.14349) and IIFL (Datta et al., CoRL 2023) restates it::

    ROHE = (M / N) * sum_t sum_i r_t^i / (1 + sum_t ||alpha_t||_F^2)

with ``r_t^i`` robot ``i``'s reward at step ``t`` and ``alpha_t`` the ``N x M`` 0/1 allocation
matrix at ``t``, so ``||alpha_t||_F^2`` is the number of teachers attending a robot at ``t``
and the denominator one plus the human actions: every attended robot-step, reset steps
included, as the benchmark counts them (``plotting/process_logs.py`` lines 65-69 of
BerkeleyAutomation/ifl_benchmark at d35f0f8). The benchmark's plot script (``plotting/plot.py``
lines 28-31, its README: "cumulative_successes cumulative_human_actions (ROHE)") plots the
difference ``successes - 0.01 * human actions`` instead: both counts are in every row
(``fleet_successes``, ``fleet_human_actions``) to recompute it. In the reference an
allocated human always acts (``iflb/parallel_experiment.py`` lines 169-204), so an attended
step is a human action; here the mixing rule may let the learner drive an attended robot, so
the steps a human acted (drove the robot, or spent resetting it) are counted apart
(``fleet_acted_steps``), with their ROHE (``fleet_rohe_acted``); ``fleet_human_actions``
stays the attended robot-steps. The reward is the env's ``("next", "reward")``; the tally's
row has ROHE for the episode (``fleet_rohe``) and :func:`run_totals` for the run so far
(``fleet_run_rohe``).

Examples:
    >>> rohe(total_reward=30.0, human_actions=5, num_teachers=2, num_robots=4)
    2.5
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_upms import keys


def rohe(total_reward: float, human_actions: int, num_teachers: int, num_robots: int) -> float:
    """``(M / N) * total_reward / (1 + human_actions)`` (module docstring)."""
    return num_teachers / num_robots * float(total_reward) / (1 + int(human_actions))


class FleetTally:
    """Accumulates a fleet's metrics over the batches ``[*robots, T]`` of one episode.

    Args:
        num_teachers: M.
        num_robots: N (the env's batch).

    Examples:
        >>> from tensordict import TensorDict
        >>> tally = FleetTally(num_teachers=2, num_robots=2)
        >>> tally.add(TensorDict({
        ...     ("fleet", "teacher"): torch.tensor([[[0], [0]], [[-1], [1]]]),
        ...     ("fleet", "idle"): torch.tensor([[[False], [False]], [[True], [False]]]),
        ...     ("fleet", "reset_done"): torch.zeros(2, 2, 1, dtype=torch.bool),
        ...     ("next", "reward"): torch.ones(2, 2, 1),
        ... }, [2, 2]))
        >>> row = tally.result()
        >>> row["fleet_human_actions"], row["fleet_idle_robot_steps"], row["fleet_rohe"]
        (3, 1, 1.0)
        >>> row["fleet_acted_steps"]  # no ("mix", "source") in the batch: every attended step
        3
        >>> row["fleet_utilisation_teacher0"], row["fleet_utilisation_teacher1"]
        (1.0, 0.5)
    """

    def __init__(self, num_teachers: int, num_robots: int) -> None:
        self.num_teachers, self.num_robots = int(num_teachers), int(num_robots)
        self.steps = self.human_actions = self.acted = self.idle = self.resets = 0
        self.reward = 0.0
        self.successes: int | None = 0
        self.busy = torch.zeros(self.num_teachers, dtype=torch.long)

    def add(self, batch: TensorDictBase) -> None:
        """Adds one collected batch ``[*robots, T]``: its steps, the teachers' actions, the idle
        robot-steps, the hard resets, the reward and (where the env writes it) the successes."""
        teacher = batch.get(keys.FLEET_TEACHER).reshape(-1)
        self.steps += batch.numel() // self.num_robots
        on = teacher[teacher >= 0]
        self.human_actions += int(on.numel())
        self.busy += torch.bincount(on.cpu(), minlength=self.num_teachers)[: self.num_teachers]
        idle = batch.get(keys.FLEET_IDLE).reshape(-1)
        source = batch.get(keys.MIX_SOURCE, None)
        acted = teacher >= 0
        if source is not None:  # drove (the teacher's action ran) or reset its robot
            acted = acted & ((source.reshape(-1) == keys.SOURCE_TEACHER) | idle)
        self.acted += int(acted.sum())
        self.idle += int(idle.sum())
        self.resets += int(batch.get(keys.FLEET_RESET_DONE).sum())
        reward = batch.get(keys.next_key(keys.REWARD), None)
        if reward is not None:
            self.reward += float(reward.sum())
        success = batch.get(keys.next_key(keys.SUCCESS), None)
        if success is None or self.successes is None:
            self.successes = None
        else:
            self.successes += int(success.sum())

    def result(self) -> dict[str, Any]:
        """The episode's fleet metrics (``fleet_*``; successes None where the env has none)."""
        steps = max(self.steps, 1)
        share = (self.busy.double() / steps).tolist()
        row: dict[str, Any] = {
            "fleet_teachers": self.num_teachers,
            "fleet_human_actions": self.human_actions,
            "fleet_idle_robot_steps": self.idle,
            "fleet_hard_resets": self.resets,
            "fleet_successes": self.successes,
            "fleet_rohe": rohe(self.reward, self.human_actions, self.num_teachers, self.num_robots),
            "fleet_acted_steps": self.acted,
            "fleet_rohe_acted": rohe(self.reward, self.acted, self.num_teachers, self.num_robots),
            "fleet_utilisation": sum(share) / self.num_teachers,
        }
        row.update({f"fleet_utilisation_teacher{j}": s for j, s in enumerate(share)})
        return row


def run_totals(previous: Sequence[dict[str, Any]], row: dict[str, Any]) -> dict[str, Any]:
    """The run so far, ``row`` included: cumulative successes and ROHE over every episode
    (the paper's ROHE is the run's). Rows without fleet metrics are skipped.

    Examples:
        >>> a = {"reward": 10.0, "fleet_human_actions": 4, "fleet_successes": 1,
        ...      "fleet_teachers": 1, "num_envs": 2}
        >>> run_totals([a], dict(a))
        {'fleet_cumulative_successes': 2, 'fleet_run_rohe': 1.1111111111111112}
    """
    rows = [r for r in [*previous, row] if "fleet_human_actions" in r]
    successes = [r.get("fleet_successes") for r in rows]
    reward = sum(float(r.get("reward") or 0.0) for r in rows)
    actions = sum(int(r["fleet_human_actions"]) for r in rows)
    return {
        "fleet_cumulative_successes": None if None in successes else sum(successes),
        "fleet_run_rohe": rohe(reward, actions, row["fleet_teachers"], row["num_envs"]),
    }
