"""torchrl_upms: safe interactive imitation learning (UPMS) as TorchRL modules.

The public names below are imported on first use: ``import torchrl_upms`` itself imports no
torch (the command line answers ``--help`` and argument errors without it).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the names for type checkers and IDEs, as eager imports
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
    from torchrl_upms.trainers.algorithms import (
        Algorithm,
        algorithm_names,
        make_algorithm,
        register,
    )
    from torchrl_upms.trainers.losses import ImitationLoss
    from torchrl_upms.trainers.trainer import InteractiveTrainer

# Each public name -> the module that defines it: imported on first use (PEP 562), so that
# ``import torchrl_upms.cli.main`` (the command's --help and argument errors) needs no torch.
_LAZY = {
    "keys": "torchrl_upms.keys",
    "evaluate": "torchrl_upms.collectors.evaluation",
    "InteractiveCollector": "torchrl_upms.collectors.interactive",
    "RationalSamplingCollector": "torchrl_upms.collectors.interactive",
    "BackendConfig": "torchrl_upms.config",
    "TrainerConfig": "torchrl_upms.config",
    "Decision": "torchrl_upms.mixing",
    "MixPolicyBase": "torchrl_upms.mixing",
    "RationalMixPolicy": "torchrl_upms.mixing",
    "TeacherQuery": "torchrl_upms.mixing",
    "confidence": "torchrl_upms.mixing",
    "rational_weights": "torchrl_upms.mixing",
    "EnsembleUncertainty": "torchrl_upms.modules.ensemble",
    "EXPLORERS": "torchrl_upms.modules.explorers",
    "GaussianExplorer": "torchrl_upms.modules.explorers",
    "UniformExplorer": "torchrl_upms.modules.explorers",
    "make_explorer": "torchrl_upms.modules.explorers",
    "MCDropoutUncertainty": "torchrl_upms.modules.mc_dropout",
    "GatedTeacher": "torchrl_upms.modules.teachers",
    "TeacherBase": "torchrl_upms.modules.teachers",
    "teacher_state_primer": "torchrl_upms.modules.teachers",
    "with_teacher_state": "torchrl_upms.modules.teachers",
    "AggregatedDataset": "torchrl_upms.trainers.aggregation",
    "LabelRule": "torchrl_upms.trainers.aggregation",
    "algorithm_names": "torchrl_upms.trainers.algorithms",
    "make_algorithm": "torchrl_upms.trainers.algorithms",
    "ImitationLoss": "torchrl_upms.trainers.losses",
    "Algorithm": "torchrl_upms.trainers.algorithms",
    "register": "torchrl_upms.trainers.algorithms",
    "InteractiveTrainer": "torchrl_upms.trainers.trainer",
}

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


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'torchrl_upms' has no attribute {name!r}")
    module = importlib.import_module(_LAZY[name])
    value = module if name == "keys" else getattr(module, name)
    globals()[name] = value  # once
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
