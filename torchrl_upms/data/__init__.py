"""A run's data in and out: its episode record read back as steps and trajectories, exported
to the formats the field shares data in (LeRobot v3.0, Minari: the ``data`` extra), its saved
learner rebuilt and scored, demonstrations read back in to seed a run, and a run built from
its spec (:func:`build_trainer`).

Examples:
    >>> from torchrl_upms.data import load_record
    >>> load_record("no-such-run")
    Traceback (most recent call last):
    ...
    FileNotFoundError: No episode record at no-such-run: no-such-run/meta.json is missing.
"""

from torchrl_upms.data.demonstrations import load_demonstrations
from torchrl_upms.data.export import FORMATS, export
from torchrl_upms.data.learner_io import load_learner
from torchrl_upms.data.record import Record, load_record
from torchrl_upms.data.run_builder import BuiltRun, build_trainer
from torchrl_upms.data.scoring import score

__all__ = [
    "FORMATS",
    "BuiltRun",
    "Record",
    "build_trainer",
    "export",
    "load_demonstrations",
    "load_learner",
    "load_record",
    "score",
]
