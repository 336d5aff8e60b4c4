"""A recipe's parser kept between commands, so ``--help`` and argument errors need no torch.

A recipe's module imports torch, torchrl and its simulator (seconds) before its parser exists.
The first time a recipe's command runs, its parser (``make_parser(prog, defaults)``) is pickled
to the user's cache folder (:func:`cache_folder`: ``$TORCHRL_UPMS_CACHE``, else
``$XDG_CACHE_HOME/torchrl_upms/parsers``, else ``~/.cache/torchrl_upms/parsers``), under a key
of the package's source files (each ``.py`` file's path, size and modification time), the
site-packages folders (installing or removing a package changes them), the Python version, the
program name and the defaults: any change makes a new key (the older file is removed), so a
parser is never stale. The next commands parse their flags with the cached parser before the
recipe is imported: ``--help`` prints and an argument error exits 2 at once; valid flags go on
to the recipe, which parses them again (and checks what a parser alone cannot, e.g. the run
folders: those errors still come after the imports).

Only parsers whose parts are all plain (argparse, the flag types of
:mod:`~torchrl_upms.cli.flag_types`, :mod:`~torchrl_upms.cli.flags`, the configs) are cached,
a class of another module of the package held as a :class:`LazyClass` (imported when a flag is
checked against it); the cache is read with an unpickler that accepts those modules alone. A
cache folder that cannot be written only means the slow path every time.

Examples:
    >>> import argparse, tempfile
    >>> from torchrl_upms.cli.flag_types import POSITIVE_INT
    >>> parser = argparse.ArgumentParser(prog="demo")
    >>> _ = parser.add_argument("--horizon", type=POSITIVE_INT, default=8)
    >>> folder = tempfile.mkdtemp()
    >>> store(parser, "demo", None, folder=folder)
    True
    >>> load("demo", None, folder=folder).parse_args(["--horizon", "3"]).horizon
    3
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import pickle
import sys
import types
from pathlib import Path
from typing import Any

from torchrl_upms._utils.compat import parser_actions, parser_defaults

# The modules whose functions and classes a cached parser may hold.
ALLOWED = frozenset(
    {
        "argparse",
        "builtins",
        "copyreg",
        "re",
        "enum",
        "functools",
        "collections",
        "pathlib",
        "dataclasses",
        "math",
        "torchrl_upms.cli.flag_types",
        "torchrl_upms.cli.flags",
        "torchrl_upms.cli.parser_cache",
        "torchrl_upms.config",
        "torchrl_upms.checks",
    }
)
PACKAGE = Path(__file__).resolve().parents[1]
CACHE_ENV = "TORCHRL_UPMS_CACHE"  # the cache's folder ("": none), e.g. for tests


def _identity(text: str) -> str:
    """argparse's own default type (a local function there, so not picklable)."""
    return text


def _identity_type() -> Any:
    return _identity


class LazyClass:
    """A class of the package named in a cached parser (e.g. a config a flag is checked
    against), imported when first called: loading the parser imports nothing heavy."""

    def __init__(self, module: str, qualname: str) -> None:
        self.module, self.qualname, self.__name__ = module, qualname, qualname.rpartition(".")[2]

    def __reduce__(self) -> tuple:
        return (LazyClass, (self.module, self.qualname))

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        import importlib

        value: Any = importlib.import_module(self.module)
        for part in self.qualname.split("."):
            value = getattr(value, part)
        return value(*args, **kwargs)


def cache_folder() -> Path | None:
    """``$TORCHRL_UPMS_CACHE`` (empty: no cache), else ``$XDG_CACHE_HOME/torchrl_upms/parsers``
    (``~/.cache`` without it)."""
    if CACHE_ENV in os.environ:
        return Path(os.environ[CACHE_ENV]) if os.environ[CACHE_ENV] else None
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "torchrl_upms" / "parsers"


def _stamp(path: Path) -> str:
    try:
        stat = path.stat()
    except OSError:
        return f"{path}:-"
    return f"{path}:{stat.st_size}:{stat.st_mtime_ns}"


def _site_folders() -> list[str]:
    import site

    folders = list(getattr(site, "getsitepackages", list)())
    user = getattr(site, "getusersitepackages", lambda: "")()
    return [*folders, user] if user else folders


def cache_key(prog: str, defaults: dict | None) -> str:
    """The key of ``prog``'s parser: the package's source files, the site-packages folders (a
    package installed or removed changes them), Python, the program and its defaults."""
    digest = hashlib.sha256(f"{sys.version}\0{prog}\0{sorted((defaults or {}).items())}".encode())
    for path in [*sorted(PACKAGE.rglob("*.py")), *map(Path, _site_folders())]:
        digest.update((_stamp(path) + "\0").encode())
    return digest.hexdigest()[:32]


class _Pickler(pickle.Pickler):
    def reducer_override(self, obj: Any) -> Any:
        if not isinstance(obj, (types.FunctionType, types.BuiltinFunctionType, type)):
            return NotImplemented
        module, name = getattr(obj, "__module__", "") or "", getattr(obj, "__qualname__", "")
        if module == "argparse" and "<locals>" in name:  # ArgumentParser's identity type
            return (_identity_type, ())
        if isinstance(obj, type) and module.startswith("torchrl_upms.") and module not in ALLOWED:
            if "<locals>" not in name:  # e.g. a config class: imported when a flag is checked
                return (LazyClass, (module, name))
        if module not in ALLOWED or "<locals>" in name:
            raise pickle.PicklingError(f"{module}.{name} is not cached")
        return NotImplemented


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if module not in ALLOWED:
            raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a cached parser")
        return super().find_class(module, name)


def _slug(prog: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in prog)


def _file(prog: str, defaults: dict | None, folder: str | Path | None) -> Path | None:
    root = Path(folder) if folder is not None else cache_folder()
    if root is None:
        return None
    return root / f"{_slug(prog)}.{cache_key(prog, defaults)}.pickle"


def store(
    parser: argparse.ArgumentParser,
    prog: str,
    defaults: dict | None,
    *,
    folder: str | Path | None = None,
) -> bool:
    """Caches ``parser`` (atomically); whether it was (False: not plain, or not writable)."""
    buffer = io.BytesIO()
    try:
        _Pickler(buffer).dump(parser)
    except (pickle.PicklingError, TypeError, AttributeError):
        return False
    path = _file(prog, defaults, folder)
    if path is None:
        return False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(buffer.getvalue())
        os.replace(tmp, path)
        for old in path.parent.glob(f"{_slug(prog)}.*.pickle"):  # the package's earlier states
            if old != path:
                old.unlink(missing_ok=True)
    except OSError:
        return False
    return True


def load(
    prog: str, defaults: dict | None, *, folder: str | Path | None = None
) -> argparse.ArgumentParser | None:
    """The cached parser of ``prog`` with ``defaults`` (None: none for this package state)."""
    path = _file(prog, defaults, folder)
    if path is None:
        return None
    try:
        with path.open("rb") as f:
            parser = _Unpickler(f).load()
    except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError):
        return None
    if not isinstance(parser, argparse.ArgumentParser):
        return None
    _suppress(parser)
    return parser


def _suppress(parser: argparse.ArgumentParser) -> None:
    """argparse tells ``SUPPRESS`` by identity (``is``): the unpickled copies made the one."""
    for action in parser_actions(parser):
        for name in ("default", "help", "dest", "metavar", "nargs"):
            if getattr(action, name, None) == argparse.SUPPRESS:
                setattr(action, name, argparse.SUPPRESS)
    if parser.argument_default == argparse.SUPPRESS:
        parser.argument_default = argparse.SUPPRESS
    if parser.usage == argparse.SUPPRESS:
        parser.usage = argparse.SUPPRESS
    defaults = parser_defaults(parser)
    for key, value in list(defaults.items()):
        if value == argparse.SUPPRESS:
            defaults[key] = argparse.SUPPRESS


def parse_early(
    module_name: str, flags: list[str], prog: str, defaults: dict | None = None
) -> None:
    """Parses ``flags`` with the cached parser of the recipe or command ``module_name``
    before it is imported (``--help``: exit 0; an argument error: exit 2); without one,
    builds its parser and caches it for the next command (the module parses ``flags``
    itself)."""
    parser = load(prog, defaults)
    if parser is not None:
        parser.parse_args(flags)
        return
    import importlib

    make = getattr(importlib.import_module(module_name), "make_parser", None)
    try:  # a recipe's make_parser(prog, defaults), a command's make_parser(prog)
        built = None if make is None else make(prog) if defaults is None else make(prog, defaults)
    except TypeError:  # a parser made another way
        built = None
    if isinstance(built, argparse.ArgumentParser):
        store(built, prog, defaults)
