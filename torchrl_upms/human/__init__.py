"""Human teachers: a person at a keyboard or gamepad with a live view, or a simulated one.

* :class:`HumanTeacher`: ``U_T = 0`` while the takeover input is active, ``inf`` otherwise;
  its action is the device's command mapped onto the env's action (:class:`CommandMapping`).
* Input devices behind one protocol (:class:`InputDevice`: ``poll() -> InputState``):
  :class:`~torchrl_upms.human.keyboard.KeyboardInput`,
  :class:`~torchrl_upms.human.gamepad.GamepadInput` (pygame, the ``human`` extra) and
  :class:`ScriptedInput` (programmed or recorded: :class:`InputRecorder`).
* :class:`~torchrl_upms.human.view.LiveView` (the window) and :class:`RealTimePacing`
  (transforms), wired into a run by :class:`TeachingSession`.
* :class:`SimulatedHuman`: a scripted teacher with a person's flaws (:class:`HumanFlaws`).
* :class:`Teaching`: who teaches each run of a command, as its run spec's teacher says.

pygame is imported when a window or a device is opened, so this package imports without it.
"""

from torchrl_upms.human.flaws import HumanFlaws, delay_in_steps
from torchrl_upms.human.input import InputDevice, InputRecorder, InputState, ScriptedInput
from torchrl_upms.human.mapping import AxisBinding, CommandMapping
from torchrl_upms.human.pacing import RealTimePacing, env_frame_rate
from torchrl_upms.human.session import TeachingSession
from torchrl_upms.human.simulated import SimulatedHuman
from torchrl_upms.human.teacher import HumanTeacher
from torchrl_upms.human.teaching import Teaching, person_mapping

__all__ = [
    "AxisBinding",
    "CommandMapping",
    "HumanFlaws",
    "HumanTeacher",
    "InputDevice",
    "InputRecorder",
    "InputState",
    "RealTimePacing",
    "ScriptedInput",
    "SimulatedHuman",
    "Teaching",
    "TeachingSession",
    "delay_in_steps",
    "env_frame_rate",
    "person_mapping",
]
