"""torchrl_upms: safe interactive imitation learning (UPMS) as TorchRL modules."""

from torchrl_upms import keys
from torchrl_upms.aggregation import AggregatedDataset, LabelRule
from torchrl_upms.algorithms import Algorithm, algorithm_names, make_algorithm, register
from torchrl_upms.collectors import RationalSamplingCollector
from torchrl_upms.explorers import AuthorsLaneExplorer, GaussianExplorer, UniformExplorer
from torchrl_upms.mix_policy import MixPolicyBase
from torchrl_upms.mixing import RationalMixPolicy, confidence, rational_weights
from torchrl_upms.teachers import GatedTeacher, LazyTeacher, TeacherBase, teacher_state_primer
from torchrl_upms.training import InteractiveTrainer, evaluate
from torchrl_upms.uncertainty import EnsembleUncertainty, MCDropoutUncertainty

__all__ = [
    "AggregatedDataset",
    "Algorithm",
    "AuthorsLaneExplorer",
    "EnsembleUncertainty",
    "GatedTeacher",
    "GaussianExplorer",
    "InteractiveTrainer",
    "LabelRule",
    "LazyTeacher",
    "MCDropoutUncertainty",
    "MixPolicyBase",
    "RationalMixPolicy",
    "RationalSamplingCollector",
    "TeacherBase",
    "UniformExplorer",
    "algorithm_names",
    "confidence",
    "evaluate",
    "keys",
    "make_algorithm",
    "rational_weights",
    "register",
    "teacher_state_primer",
]

__version__ = "0.1.0"
