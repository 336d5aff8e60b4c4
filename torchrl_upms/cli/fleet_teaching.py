"""The lane recipe's fleet (``--fleet-robots N``): M teachers for the env's N robots.

:class:`FleetTeaching` is the recipe's :class:`~torchrl_upms.human.teaching.Teaching` when the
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

from pathlib import Path

from tensordict import NestedKey
from torchrl.envs import EnvBase

from torchrl_upms.fleet import FleetTeacher, with_fleet_state
from torchrl_upms.human.fleet_session import FleetTeachingSession
from torchrl_upms.human.teaching import Teaching, simulated_person
from torchrl_upms.run_spec import RunSpec

PERSON_SLOT = 0  # the person is teacher 0 (fleet_utilisation_teacher0 is theirs)


class FleetTeaching(Teaching):
    """Who teaches each run of a fleet, as its spec's teacher and fleet say (module docstring).

    Args:
        out: the output folder.
        pose_key: the env's key of every robot's pose (the fleet view draws them there).
    """

    def __init__(self, out: Path, *, pose_key: NestedKey) -> None:
        super().__init__(out)
        self.pose_key = pose_key

    def _slots(self, spec: RunSpec, env: EnvBase, script) -> list:
        teacher, fleet = spec.teacher, spec.fleet
        assert teacher is not None and fleet is not None
        m = fleet.teachers
        if teacher.kind == "script":
            return [script] * m
        if teacher.kind == "simulated-human":
            return [simulated_person(spec, env, script, env.action_spec_unbatched)] * m
        self.session = self.open_session(
            FleetTeachingSession, spec, env, script, live_slot=PERSON_SLOT, pose_key=self.pose_key
        )
        return [self.session.teacher] + [script] * (m - 1)

    def setup(self, spec: RunSpec, env: EnvBase, script):
        """The env (with the fleet's state, and the person's view) and the fleet of the run."""
        fleet_spec, teacher = spec.fleet, spec.teacher
        assert fleet_spec is not None and teacher is not None
        fleet = FleetTeacher(
            self._slots(spec, env, script),
            num_robots=fleet_spec.robots,
            priority=fleet_spec.priority,
            priority_params=fleet_spec.params,
            min_time=fleet_spec.min_time,
            reset_time=fleet_spec.reset_time,
            action_spec=env.action_spec_unbatched,
            seed=spec.trainer.seed,
            live_slots=[PERSON_SLOT] if teacher.kind == "human" else [],
        )
        env = with_fleet_state(env, fleet)
        if isinstance(self.session, FleetTeachingSession):  # the only kind made here
            self.session.attach_fleet(fleet)
            env = self.session.attach_env(env)
        return env, fleet
