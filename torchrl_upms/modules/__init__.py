"""The policy-side modules: teachers, explorers, learner-side uncertainty and the learners.

Examples:
    >>> from torchrl_upms.modules import MCDropoutUncertainty, make_state_learner
    >>> isinstance(make_state_learner(3), MCDropoutUncertainty)
    True
"""

from torchrl_upms.modules.ensemble import EnsembleUncertainty
from torchrl_upms.modules.explorers import GaussianExplorer, UniformExplorer, make_explorer
from torchrl_upms.modules.mc_dropout import MCDropoutUncertainty
from torchrl_upms.modules.models import make_camera_learner, make_state_learner
from torchrl_upms.modules.teachers import (
    GatedTeacher,
    TeacherBase,
    teacher_state_primer,
    with_teacher_state,
)

__all__ = [
    "EnsembleUncertainty",
    "GatedTeacher",
    "GaussianExplorer",
    "MCDropoutUncertainty",
    "TeacherBase",
    "UniformExplorer",
    "make_camera_learner",
    "make_explorer",
    "make_state_learner",
    "teacher_state_primer",
    "with_teacher_state",
]
