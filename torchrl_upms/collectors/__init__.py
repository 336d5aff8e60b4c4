"""Collection: the interactive collector, evaluation of the learner alone, worker health.

Examples:
    >>> from torchrl_upms.collectors import InteractiveCollector, evaluate
    >>> InteractiveCollector.__name__
    'InteractiveCollector'
"""

from torchrl_upms.collectors.evaluation import Evaluation, evaluate
from torchrl_upms.collectors.interactive import InteractiveCollector
from torchrl_upms.collectors.workers import WorkerDied

__all__ = ["Evaluation", "InteractiveCollector", "WorkerDied", "evaluate"]
