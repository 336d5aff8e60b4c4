"""torchrl_upms: safe interactive imitation learning (UPMS) as TorchRL modules."""

from torchrl_upms import keys
from torchrl_upms.explorers import AuthorsLaneExplorer, GaussianExplorer, UniformExplorer
from torchrl_upms.mixing import RationalMixPolicy, confidence, rational_weights
from torchrl_upms.teachers import GatedTeacher, LazyTeacher, TeacherBase, teacher_state_primer
from torchrl_upms.uncertainty import EnsembleUncertainty, MCDropoutUncertainty

__all__ = [
    "AuthorsLaneExplorer",
    "EnsembleUncertainty",
    "GatedTeacher",
    "GaussianExplorer",
    "LazyTeacher",
    "MCDropoutUncertainty",
    "RationalMixPolicy",
    "TeacherBase",
    "UniformExplorer",
    "confidence",
    "keys",
    "rational_weights",
    "teacher_state_primer",
]

__version__ = "0.1.0"
