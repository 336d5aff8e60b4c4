"""Training: the interactive trainer, dataset aggregation, the loss, the algorithm registry and
the run's checkpoint.

Examples:
    >>> from torchrl_upms.trainers import algorithm_names
    >>> "upms" in algorithm_names()
    True
"""

from torchrl_upms.trainers.aggregation import AggregatedDataset, LabelRule
from torchrl_upms.trainers.algorithms import Algorithm, algorithm_names, make_algorithm, register
from torchrl_upms.trainers.losses import ImitationLoss
from torchrl_upms.trainers.trainer import InteractiveTrainer

__all__ = [
    "AggregatedDataset",
    "Algorithm",
    "ImitationLoss",
    "InteractiveTrainer",
    "LabelRule",
    "algorithm_names",
    "make_algorithm",
    "register",
]
