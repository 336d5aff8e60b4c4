"""The lane recipe's fleet (``--fleet-robots N``): M teachers for the env's N robots.

:class:`FleetTeaching` is the recipe's :class:`~torchrl_upms.cli.teaching.Teaching` when the
``--fleet-*`` flags (:func:`~torchrl_upms.cli.fleet_flags.add_fleet_flags`) ask for a fleet: every
run's teacher is a :class:`~torchrl_upms.fleet.teacher.FleetTeacher` over

* ``--teacher script``: M scripted teachers;
* ``--teacher simulated-human``: M simulated people with the ``HumanFlaws`` flags' flaws;
* ``--teacher human``: the person (teacher 0, a live slot: they choose their robot, see
  :mod:`~torchrl_upms.fleet.live`) and M - 1 scripted teachers, in the
  :class:`~torchrl_upms.human.fleet_view.FleetView` (which replaces the live view); the
  keyboard's polls are recorded to ``OUT/inputs/RUN.jsonl`` and replay with ``--input replay``.

    python examples/lane_following.py --fleet-robots 8 --fleet-teachers 2 --teacher human
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tensordict import NestedKey
from torchrl.envs import EnvBase

from torchrl_upms.cli.teaching import Teaching
from torchrl_upms.fleet import FleetTeacher, with_fleet_state
from torchrl_upms.human.fleet_session import FleetTeachingSession
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.human.pacing import env_frame_rate
from torchrl_upms.human.simulated import SimulatedHuman

PERSON_SLOT = 0  # the person is teacher 0 (fleet_utilisation_teacher0 is theirs)


class FleetTeaching(Teaching):
    """What ``--teacher`` and ``--fleet-*`` ask for, for every run (module docstring).

    Args:
        args: the parsed flags (``check_fleet_flags`` has set ``fleet_params``).
        out: the output folder.
        pose_key: the env's key of every robot's pose (the fleet view draws them there).
    """

    def __init__(self, args: argparse.Namespace, out: Path, *, pose_key: NestedKey) -> None:
        super().__init__(args, out)
        self.pose_key = pose_key

    def _slots(
        self,
        env: EnvBase,
        script,
        mapping: CommandMapping,
        run: str,
        seed: int,
        horizon: int | None,
    ) -> list:
        m = self.args.fleet_teachers
        if self.kind == "script":
            return [script] * m
        if self.kind == "simulated-human":
            rate = env_frame_rate(env)
            if rate is None:
                name = type(env).__name__
                raise ValueError(f"{name} tells no frame rate for the simulated human's delays.")
            person = SimulatedHuman.from_flaws(
                script,
                self.flaws,
                frame_rate=rate,
                action_spec=env.action_spec_unbatched,
                seed=seed,
            )
            return [person] * m
        self.session = FleetTeachingSession(
            self._device(run),
            mapping,
            live_slot=PERSON_SLOT,
            pose_key=self.pose_key,
            record_to=None if self.args.input == "replay" else self.recording(run),
            takeover=self.args.takeover,
            view=self.live and not self.args.no_view,
            pace=self.live,
            horizon=horizon,
            screenshot=self.args.screenshot,
        )
        return [self.session.teacher] + [script] * (m - 1)

    def setup(
        self,
        env: EnvBase,
        script,
        mapping: CommandMapping,
        *,
        run: str,
        seed: int = 0,
        horizon: int | None = None,
    ):
        """The env (with the fleet's state, and the person's view) and the fleet of one run."""
        args = self.args
        fleet = FleetTeacher(
            self._slots(env, script, mapping, run, seed, horizon),
            num_robots=args.fleet_robots,
            priority=args.fleet_priority,
            priority_params=args.fleet_params,
            min_time=args.fleet_min_time,
            reset_time=args.fleet_reset_time,
            action_spec=env.action_spec_unbatched,
            seed=seed,
            live_slots=[PERSON_SLOT] if self.kind == "human" else [],
        )
        env = with_fleet_state(env, fleet)
        if isinstance(self.session, FleetTeachingSession):  # the only kind made here
            self.session.attach_fleet(fleet)
            env = self.session.attach_env(env)
        return env, fleet
