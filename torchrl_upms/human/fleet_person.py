"""FleetPerson: a person at an input device as one live slot of a fleet of teachers.

In a :class:`~torchrl_upms.fleet.teacher.FleetTeacher` made with ``live_slots``, the slot's
teacher is a :class:`FleetPerson`: a :class:`~torchrl_upms.human.teacher.HumanTeacher` on
every row of the fleet (the fleet takes its outputs only on the robot its slot attends), whose
polls also carry the person's requests of the allocation (:attr:`InputState.requests
<torchrl_upms.human.input.InputState>`: the keyboard's TAB, BACKSPACE and R), passed on to the
fleet (:meth:`attach`) when the device is polled, so the fleet's allocation of that same step
applies them:

* ``"next"``: attend the top of the queue (``fleet.request(slot)``);
* ``"release"``: free the robot attended (``fleet.release(slot)``);
* ``"reset"``: perform its hard reset (``fleet.reset(slot)``).

Holding the takeover (SPACE) drives the robot attended with the steering keys, as with one
robot: ``U_T = 0`` there while held, ``inf`` otherwise; its commands are labels only where held.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_upms.human.input import InputState, ScriptedInput
    >>> from torchrl_upms.human.mapping import CommandMapping
    >>> class Fleet:  # what attach() needs: request, release and reset of a slot
    ...     def request(self, slot, robot=None): print("request", slot, robot)
    ...     def release(self, slot): print("release", slot)
    ...     def reset(self, slot): print("reset", slot)
    >>> device = ScriptedInput([InputState(takeover=True, requests=("next",))])
    >>> person = FleetPerson(device, CommandMapping.lane(cruise=0.5))
    >>> person.attach(Fleet(), slot=0)
    >>> person.uncertainty_step(TensorDict({}, [3]))["teacher", "uncertainty"].flatten()
    request 0 None
    tensor([0., 0., 0.])
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_upms.human.input import InputState
from torchrl_upms.human.teacher import HumanTeacher


class FleetPerson(HumanTeacher):
    """A person as a fleet's live slot (module docstring); the arguments are
    :class:`~torchrl_upms.human.teacher.HumanTeacher`'s but ``env_index`` and ``others`` (the
    fleet chooses the robot, its other teachers drive the rest)."""

    def __init__(self, device, mapping, *, takeover: str = "hold", on_pause=None) -> None:
        super().__init__(device, mapping, takeover=takeover, on_pause=on_pause)
        self.fleet = None
        self.slot: int | None = None
        self.requests: list[str] = []  # every request polled, in order

    def attach(self, fleet, slot: int) -> None:
        """Passes the person's requests on to ``fleet`` (its ``request``, ``release`` and
        ``reset`` of ``slot``; :class:`~torchrl_upms.fleet.teacher.FleetTeacher` has them)."""
        for name in ("request", "release", "reset"):
            if not callable(getattr(fleet, name, None)):
                raise TypeError(f"FleetPerson.attach: {type(fleet).__name__} has no {name}().")
        if not isinstance(slot, int) or slot < 0:
            raise ValueError(f"FleetPerson.attach: slot must be an int >= 0, got {slot!r}.")
        self.__dict__["fleet"] = fleet  # not a submodule: the fleet holds this teacher
        self.slot = slot

    def poll(self) -> InputState:
        state = super().poll()
        for request in state.requests:
            self.requests.append(request)
            if self.fleet is None:
                continue
            if request == "next":
                self.fleet.request(self.slot)
            else:
                getattr(self.fleet, request)(self.slot)
        return state

    def _human_rows(self, tensordict: TensorDictBase) -> torch.Tensor:
        """Every row: the fleet keeps this teacher's outputs on its slot's robot only."""
        return torch.ones(*tensordict.batch_size, 1, dtype=torch.bool, device=tensordict.device)
