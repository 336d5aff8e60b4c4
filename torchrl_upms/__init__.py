"""torchrl_upms: safe interactive imitation learning (UPMS) as TorchRL modules."""

from torchrl_upms import keys
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.collectors.interactive import InteractiveCollector, RationalSamplingCollector
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.mixing import (
    Decision,
    MixPolicyBase,
    RationalMixPolicy,
    TeacherQuery,
    confidence,
    rational_weights,
)
from torchrl_upms.modules.ensemble import EnsembleUncertainty
from torchrl_upms.modules.explorers import (
    EXPLORERS,
    GaussianExplorer,
    UniformExplorer,
    make_explorer,
)
from torchrl_upms.modules.mc_dropout import MCDropoutUncertainty
from torchrl_upms.modules.teachers import (
    GatedTeacher,
    TeacherBase,
    teacher_state_primer,
    with_teacher_state,
)
from torchrl_upms.trainers.aggregation import AggregatedDataset, LabelRule
from torchrl_upms.trainers.algorithms import algorithm_names, make_algorithm
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.registry import Algorithm, register
from torchrl_upms.trainers.trainer import InteractiveTrainer

__all__ = [
    "EXPLORERS",
    "AggregatedDataset",
    "Algorithm",
    "BackendConfig",
    "Decision",
    "EnsembleUncertainty",
    "GatedTeacher",
    "GaussianExplorer",
    "ImitationLoss",
    "InteractiveCollector",
    "InteractiveTrainer",
    "LabelRule",
    "MCDropoutUncertainty",
    "MixPolicyBase",
    "RationalMixPolicy",
    "RationalSamplingCollector",
    "TeacherBase",
    "TeacherQuery",
    "TrainerConfig",
    "UniformExplorer",
    "algorithm_names",
    "confidence",
    "evaluate",
    "keys",
    "make_algorithm",
    "make_explorer",
    "rational_weights",
    "register",
    "teacher_state_primer",
    "with_teacher_state",
]

__version__ = "0.1.0"
