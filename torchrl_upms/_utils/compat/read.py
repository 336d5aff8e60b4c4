"""The one reader of a private or undocumented name: ``getattr``, or an error naming the
installed version and the :mod:`torchrl_upms._utils.compat` function to update.

Examples:
    >>> import math
    >>> read(math, "pi", "torch", "example") == math.pi
    True
    >>> read(math, "no_such_name", "torch", "example")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    AttributeError: math has no 'no_such_name' in torch ...; torchrl_upms._utils.compat.example ...
"""

from __future__ import annotations

import importlib.metadata
import platform
import types
from typing import Any

WRITTEN_FOR = {
    "python": "3.10-3.13",
    "torch": "2.13",
    "torchrl": "0.14.1",
    "gymnasium": "1.x",
    "ray": "2.x",
    "metadrive-simulator": "0.4.3",
}


def installed_version(package: str) -> str:
    """The installed version of ``package`` (``"not installed"`` without it).

    Examples:
        >>> installed_version("torch") != "not installed"
        True
    """
    if package == "python":  # the standard library's own
        return platform.python_version()
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def read(owner: Any, name: str, package: str, function: str) -> Any:
    """``getattr(owner, name)``, or an ``AttributeError`` naming the version and the function
    to update."""
    try:
        return getattr(owner, name)
    except AttributeError as err:
        where = owner.__name__ if isinstance(owner, types.ModuleType) else type(owner).__name__
        raise AttributeError(
            f"{where} has no {name!r} in {package} {installed_version(package)}; "
            f"torchrl_upms._utils.compat.{function} reads it (written for {package} "
            f"{WRITTEN_FOR[package]}): update that function for this version."
        ) from err
