"""What a run leaves behind: torchrl loggers, the learner's video, and the reports (the
Table-I summary, the metrics CSV, Fig. 3 and the console table).

Examples:
    >>> from torchrl_upms.record import summarize
    >>> summarize([{"algorithm": "upms", "seed": 0, "episode": 0, "interventions": 3}])["upms"][
    ...     "interventions"]
    (3.0, 0.0)
"""

from torchrl_upms.record.fig3 import plot_fig3
from torchrl_upms.record.loggers import make_logger
from torchrl_upms.record.reports import (
    per_episode_table,
    read_metrics_csv,
    summarize,
    summary_markdown,
    write_metrics_csv,
)
from torchrl_upms.record.video import record_evaluation

__all__ = [
    "make_logger",
    "per_episode_table",
    "plot_fig3",
    "read_metrics_csv",
    "record_evaluation",
    "summarize",
    "summary_markdown",
    "write_metrics_csv",
]
