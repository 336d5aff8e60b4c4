"""The files of a run's folder: ``config.json`` (every setting, the algorithm, the recipes, the
versions, the commit) and the final ``learner.pt``.

A trainer with a ``checkpoint_dir`` writes ``config.json`` there when its run starts, once a
resumed checkpoint is checked (:func:`write_run_config`; a refused resume leaves the file as it
was), so a crashed run still tells how it was made, and ``learner.pt``
(:func:`save_learner`) when :meth:`~torchrl_upms.trainers.trainer.InteractiveTrainer.train`
returns; a recipe gives the trainer its learner, env and evaluation recipes for ``config.json``
(:mod:`~torchrl_upms.data.recipes`), which rebuild the learner
(:func:`~torchrl_upms.data.learner_io.load_learner`) and its evaluation env.

A run's id, shared by its ``config.json``, its checkpoint and its episode record's ``meta.json``.

A run gets a fresh id when it starts, and a resumed run keeps its checkpoint's; each of the three
files stores it (``"run_id"``). :func:`check_same_run` refuses files of different runs side by
side (another run's record or checkpoint copied in), naming the file that differs. Files written
before ids existed carry none and are not compared.

Examples:
    >>> import tempfile
    >>> from torchrl_upms.config import TrainerConfig
    >>> from torchrl_upms.trainers.algorithms import make_algorithm
    >>> settings = run_config(
    ...     algorithm=make_algorithm("upms"), config=TrainerConfig(episodes=2),
    ...     learner={"factory": "torchrl_upms.modules.models.make_state_learner",
    ...              "kwargs": {"obs_dim": 7}})
    >>> run_dir = tempfile.mkdtemp()
    >>> _ = write_run_config(run_dir, settings)
    >>> saved = read_run_config(run_dir)
    >>> saved["algorithm"]["name"], saved["trainer"]["episodes"], "torch" in saved["versions"]
    ('upms', 2, True)
    >>> run_id = new_run_id()
    >>> len(run_id)
    32
    >>> check_same_run({"config.json": run_id, "record/meta.json": run_id, "old": None}) == run_id
    True
    >>> try:
    ...     check_same_run({"config.json": run_id, "record/meta.json": "0" * 32})
    ... except RunMismatchError as err:
    ...     print(err)  # doctest: +ELLIPSIS
    record/meta.json belongs to the run 000...000, not to config.json's run ... (another run's...
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import os
import platform
import subprocess
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from torchrl_upms.checks import check_instance
from torchrl_upms.run_spec import RunSpec, algorithm_settings

RUN_ID = "run_id"


class RunMismatchError(ValueError):
    """Files of different runs in one run folder (the file named)."""


def new_run_id() -> str:
    """A fresh run id (32 hex digits)."""
    return uuid.uuid4().hex


def json_run_id(path: str | Path) -> str | None:
    """The ``"run_id"`` of the JSON file ``path`` (None: no such file, or none written)."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        value: Any = json.loads(path.read_text())
    except ValueError:
        return None  # its own reader names the damage
    return value.get(RUN_ID) if isinstance(value, dict) else None


def check_same_run(ids: Mapping[str, str | None]) -> str | None:
    """Checks that every file of ``ids`` (file name -> its run id, None where it has none)
    names one run; returns it (None: no file has an id).

    Raises:
        RunMismatchError: two files name different runs (the second one named).
    """
    first: tuple[str, str] | None = None
    for name, run_id in ids.items():
        if run_id is None:
            continue
        if first is None:
            first = (name, run_id)
        elif run_id != first[1]:
            raise RunMismatchError(
                f"{name} belongs to the run {run_id}, not to {first[0]}'s run {first[1]} "
                "(another run's file in this folder)."
            )
    return None if first is None else first[1]


CONFIG_FILE = "config.json"
LEARNER_FILE = "learner.pt"
RUNS = "checkpoints"  # a command's runs: OUT/checkpoints/<algorithm>-seed<seed>/
FORMAT_VERSION = 2  # 1: written before the run spec (no teacher, optimizer, fleet, ...)
# The packages a run's config.json names the versions of: import name -> distribution name.
DISTRIBUTIONS = {
    "torch": "torch",
    "torchrl": "torchrl",
    "tensordict": "tensordict",
    "torchrl_upms": "torchrl-upms",
}


def versions() -> dict[str, str]:
    """The versions of Python and of the packages a run depends on, as installed (this
    package's own under its import name)."""
    out = {"python": platform.python_version()}
    for name, distribution in DISTRIBUTIONS.items():
        try:
            out[name] = importlib.metadata.version(distribution)
        except importlib.metadata.PackageNotFoundError:  # a source tree on the path
            out[name] = "unknown"
    return out


def git_commit() -> str | None:
    """The commit of the package's source folder when it is a git checkout, else None."""
    source = Path(__file__).resolve().parents[1]  # torchrl_upms/, above trainers/
    try:
        done = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=source, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):  # no git, or it hangs
        return None
    commit = done.stdout.strip()
    return commit if done.returncode == 0 and commit else None


def _settings(value: Any) -> Any:
    """A settings dataclass as a dict (None stays None)."""
    return None if value is None else dataclasses.asdict(value)


def run_config(
    *,
    algorithm: Any,
    config: Any = None,
    backend: Any = None,
    learner: Mapping[str, Any] | None = None,
    env: Mapping[str, Any] | None = None,
    evaluation: Mapping[str, Any] | None = None,
    spec: RunSpec | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """Everything a run's ``config.json`` holds: the run spec's JSON
    (:class:`~torchrl_upms.run_spec.RunSpec`), the versions and the commit.

    Args:
        algorithm: the run's :class:`~torchrl_upms.trainers.algorithms.Algorithm` (the
            object: a rule of your own need not be registered).
        config, backend: its ``TrainerConfig`` and ``BackendConfig`` (every field); with
            ``spec``, the spec's.
        learner: the learner's recipe (needed by ``load_learner``).
        env: the training env's recipe.
        evaluation: how the learner is scored: ``{"env": recipe, "horizon": int,
            "seeds": [int, ...], "metrics": recipe or None}``.
        spec: the whole run spec (its every part; the arguments above are then not given).
        extra: more JSON values (e.g. the command line's flags).
    """
    if spec is not None:
        body = spec.to_json()
    else:
        body = {
            "trainer": _settings(config),
            "backend": _settings(backend),
            "learner": None if learner is None else dict(learner),
            "env": None if env is None else dict(env),
            "evaluation": None if evaluation is None else dict(evaluation),
        }
    body.pop("algorithm", None)  # the object's: the spec's name may be a rule of your own
    return {
        "format_version": FORMAT_VERSION,
        "algorithm": algorithm_settings(algorithm),
        **body,
        "versions": versions(),
        "git_commit": git_commit(),
        **extra,
    }


def write_run_config(run_dir: str | os.PathLike, settings: Mapping[str, Any]) -> Path:
    """Writes ``settings`` to ``run_dir/config.json`` atomically (values JSON cannot hold are
    written as their ``repr``); returns the file's path."""
    path = Path(run_dir) / CONFIG_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(settings, indent=2, default=repr) + "\n")
    os.replace(tmp, path)
    return path


def read_run_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The settings of the run in ``run_dir``; a missing or unreadable file is named."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"No {CONFIG_FILE} in {run_dir}: not a run's folder (expected {path})."
        )
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from None


def read_run_spec(run_dir: str | os.PathLike) -> RunSpec:
    """The :class:`~torchrl_upms.run_spec.RunSpec` of the run in ``run_dir`` (its
    ``config.json``); a missing file, bad JSON or a bad field is named (the field by its path
    in the tree, e.g. ``trainer: TrainerConfig.horizon ...``)."""
    settings = read_run_config(run_dir)
    try:
        return RunSpec.from_json(settings)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{Path(run_dir) / CONFIG_FILE}: {err}") from None


def save_learner(run_dir: str | os.PathLike, learner: nn.Module) -> Path:
    """Writes ``learner.state_dict()`` to ``run_dir/learner.pt`` atomically; its path."""
    check_instance("learner", learner, nn.Module)
    path = Path(run_dir) / LEARNER_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(learner.state_dict(), tmp)
    os.replace(tmp, path)
    return path


def run_folder(out: str | os.PathLike, run: str) -> Path:
    """The folder of the run named ``run`` (``<algorithm>-seed<seed>``) under the output
    folder ``out``: ``out/checkpoints/run``."""
    return Path(out) / RUNS / run


def is_run_folder(folder: str | os.PathLike) -> bool:
    """Whether ``folder`` holds a run's ``config.json`` (its algorithm and trainer settings)."""
    try:
        settings = json.loads((Path(folder) / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(settings, dict) and {"algorithm", "trainer"} <= settings.keys()


def run_folder_above(path: str | os.PathLike) -> Path | None:
    """The run folder that is ``path`` or holds it (None: none), e.g. an output folder given
    inside a run's, where new runs would nest."""
    path = Path(path)
    return next((f for f in (path, *path.resolve().parents) if is_run_folder(f)), None)
