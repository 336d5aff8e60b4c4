"""FleetTeachingSession: a person wired into a fleet's run as one of its M teachers.

A :class:`~torchrl_upms.human.session.TeachingSession` whose teacher is a
:class:`~torchrl_upms.human.fleet_person.FleetPerson` and whose window is the
:class:`~torchrl_upms.human.fleet_view.FleetView`; the env has the fleet's N robots. The fleet
is made with the person's teacher in its live slot and attached here (:meth:`attach_fleet`)::

    session = FleetTeachingSession(make_input("keyboard"), CommandMapping.lane(),
                                   pose_key=ROBOT_POSE, record_to=path)
    fleet = FleetTeacher([session.teacher, script], num_robots=8, live_slots=[0])
    session.attach_fleet(fleet)
    env = session.attach_env(with_fleet_state(make_env("lane", num_envs=8), fleet))
"""

from __future__ import annotations

from tensordict import NestedKey
from torchrl.envs import EnvBase

from torchrl_upms.human.fleet_person import FleetPerson
from torchrl_upms.human.fleet_view import FleetView
from torchrl_upms.human.input import InputDevice
from torchrl_upms.human.mapping import CommandMapping
from torchrl_upms.human.session import TeachingSession


class FleetTeachingSession(TeachingSession):
    """One fleet run taught by a person in one live slot.

    Args:
        device, mapping: as :class:`~torchrl_upms.human.session.TeachingSession`'s.
        live_slot: the teacher id the person holds in the fleet.
        pose_key: the env's key of every robot's pose (the view draws them there).
        **options: :class:`~torchrl_upms.human.session.TeachingSession`'s (``record_to``,
            ``takeover``, ``view``, ``pace``, ...).
    """

    def __init__(
        self,
        device: InputDevice,
        mapping: CommandMapping,
        *,
        live_slot: int = 0,
        pose_key: NestedKey | None = None,
        **options,
    ) -> None:
        self.live_slot, self.pose_key = live_slot, pose_key
        super().__init__(device, mapping, **options)

    def make_view(self, **options) -> FleetView:
        return FleetView(live_slot=self.live_slot, pose_key=self.pose_key, **options)

    def make_teacher(self, device: InputDevice, mapping: CommandMapping, **options):
        return FleetPerson(device, mapping, **options)

    def check_env(self, env: EnvBase) -> None:
        """Any batch: the fleet's robots."""

    def attach_fleet(self, fleet) -> None:
        """The person's requests go to ``fleet`` (a
        :class:`~torchrl_upms.fleet.teacher.FleetTeacher` with ``live_slot`` among its live
        slots, this session's teacher its teacher there)."""
        if self.live_slot not in getattr(getattr(fleet, "live", None), "slots", ()):
            raise ValueError(
                f"The fleet's live slots do not include this session's live_slot="
                f"{self.live_slot}: make it with live_slots=[{self.live_slot}]."
            )
        self.teacher.attach(fleet, self.live_slot)
