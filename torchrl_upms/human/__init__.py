"""Human teachers: a person at a keyboard or gamepad with a live view, or a simulated one."""

from torchrl_upms.human.pacing import RealTimePacing, env_frame_rate
from torchrl_upms.human.simulated import HumanFlaws, SimulatedHuman, delay_in_steps

__all__ = [
    "HumanFlaws",
    "RealTimePacing",
    "SimulatedHuman",
    "delay_in_steps",
    "env_frame_rate",
]
