"""A run's id, shared by its ``config.json``, its checkpoint and its episode record's ``meta.json``.

A run gets a fresh id when it starts, and a resumed run keeps its checkpoint's; each of the three
files stores it (``"run_id"``). :func:`check_same_run` refuses files of different runs side by
side (another run's record or checkpoint copied in), naming the file that differs. Files written
before ids existed carry none and are not compared.

Examples:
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

import json
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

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
