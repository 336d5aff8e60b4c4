"""The policy-side modules: teachers, explorers, learner-side uncertainty and the learners.

Examples:
    >>> from torchrl_upms.modules import MCDropoutUncertainty, make_state_learner
    >>> isinstance(make_state_learner(3), MCDropoutUncertainty)
    True
"""

from torchrl_upms.modules.categorical_uncertainty import (
    CATEGORICAL_MEASURES,
    categorical_statistics,
    categorical_summary,
    categorical_uncertainty,
)
from torchrl_upms.modules.discrete_actions import DiscreteActions, action_distance
from torchrl_upms.modules.ensemble import EnsembleUncertainty
from torchrl_upms.modules.explorers import (
    GaussianExplorer,
    SampledExplorer,
    UniformExplorer,
    make_explorer,
)
from torchrl_upms.modules.mc_dropout import MCDropoutUncertainty
from torchrl_upms.modules.models import (
    make_camera_learner,
    make_ensemble_learner,
    make_state_learner,
)
from torchrl_upms.modules.teachers import (
    GatedTeacher,
    TeacherBase,
    teacher_state_primer,
    with_teacher_state,
)

__all__ = [
    "CATEGORICAL_MEASURES",
    "DiscreteActions",
    "EnsembleUncertainty",
    "GatedTeacher",
    "GaussianExplorer",
    "MCDropoutUncertainty",
    "SampledExplorer",
    "TeacherBase",
    "UniformExplorer",
    "action_distance",
    "categorical_statistics",
    "categorical_summary",
    "categorical_uncertainty",
    "make_camera_learner",
    "make_ensemble_learner",
    "make_explorer",
    "make_state_learner",
    "teacher_state_primer",
    "with_teacher_state",
]
