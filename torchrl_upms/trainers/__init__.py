"""Training: the interactive trainer and its parts, the run spec, dataset aggregation, the loss,
the algorithm registry and the run's checkpoint.

Examples:
    >>> from torchrl_upms.trainers import algorithm_names
    >>> "upms" in algorithm_names()
    True
"""

from torchrl_upms.run_spec import (
    AlgorithmSpec,
    DemonstrationsSpec,
    EvaluationSpec,
    FleetSpec,
    OptimizerSpec,
    Recipe,
    RunSpec,
    TeacherSpec,
)
from torchrl_upms.trainers.aggregation import AggregatedDataset, LabelRule
from torchrl_upms.trainers.algorithms import Algorithm, algorithm_names, make_algorithm, register
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.run_files import read_run_spec
from torchrl_upms.trainers.trainer import InteractiveTrainer
from torchrl_upms.trainers.trainer_parts import TrainerParts, make_parts

__all__ = [
    "AggregatedDataset",
    "Algorithm",
    "AlgorithmSpec",
    "DemonstrationsSpec",
    "EvaluationSpec",
    "FleetSpec",
    "ImitationLoss",
    "InteractiveTrainer",
    "LabelRule",
    "OptimizerSpec",
    "Recipe",
    "RunSpec",
    "TeacherSpec",
    "TrainerParts",
    "algorithm_names",
    "make_algorithm",
    "make_parts",
    "read_run_spec",
    "register",
]
