"""The fence around private APIs: each function of ``torchrl_upms._utils.compat`` against the
real torch / torchrl / gymnasium object it reads (so that the upgrade that renames or drops the
private thing fails here), and a scan of the package's source that fails on a private API
read anywhere but in the ``_utils/compat/`` package (the scan itself tested on planted
snippets)."""

from __future__ import annotations

import ast
import doctest
import functools
import importlib
import importlib.util
import inspect
import math
import multiprocessing
import re
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.collectors import Collector
from torchrl.collectors.distributed import RayCollector
from torchrl.data import (
    LazyMemmapStorage,
    LazyTensorStorage,
    SamplerWithoutReplacement,
    TensorDictReplayBuffer,
)
from torchrl.envs import GymEnv, TransformedEnv

import torchrl_upms
from torchrl_upms._utils import compat
from torchrl_upms.envs import LaneFollowingEnv
from torchrl_upms.trainers.aggregation import EMPTY_SAMPLER

PACKAGE = Path(torchrl_upms.__file__).parent
COMPAT = PACKAGE / "_utils" / "compat"  # the package: one module per library
COMPAT_FILES = sorted(COMPAT.glob("*.py"))

# ------------------------------------------------------------------------------ the scanner
PRIVATE = re.compile(r"^_[A-Za-z0-9]")  # one leading underscore: private (not a dunder)
UNDOCUMENTED = {"procs", "remote_collectors", "unwrapped"}  # public names, private contents
PUBLIC_CONVENTIONS = {"_reset"}  # TorchRL's reset mask key
ALLOWED_ATTRIBUTES = {("os", "_exit")}  # the standard library's documented process exit
OWN_PREFIXES = ("torchrl_upms", "_torchrl_upms")


def _is_own_dict(node: ast.AST) -> bool:
    """``self.__dict__`` / ``vars(self)``: the object's own attributes, whose keys are ours."""
    if isinstance(node, ast.Attribute) and node.attr == "__dict__":
        return isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
    return (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name)
        and node.func.id == "vars"
        and len(node.args) == 1
        and isinstance(node.args[0], ast.Name)
        and node.args[0].id == "self"
    )


def _own_keys(tree: ast.AST) -> set[int]:
    """The string constants used as keys of the object's own dict."""
    keys = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and _is_own_dict(node.value):
            keys.add(id(node.slice))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and _is_own_dict(node.func.value)
            and node.args
        ):
            keys.add(id(node.args[0]))
    return keys


def _docstrings(tree: ast.AST) -> dict[int, str]:
    docs = {}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.body[0] if node.body else None
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                if isinstance(first.value.value, str):
                    docs[id(first.value)] = first.value.value
    return docs


def _import_findings(node: ast.Import | ast.ImportFrom) -> list[str]:
    if isinstance(node, ast.Import):
        modules, names = [a.name for a in node.names], []
    else:
        modules, names = [node.module or ""], [a.name for a in node.names]
    if any(m.startswith(OWN_PREFIXES) for m in modules):
        return []
    found = [f"import of the private module {m}" for m in modules if _private_path(m)]
    return found + [f"import of the private name {n}" for n in names if PRIVATE.match(n)]


def _private_path(module: str) -> bool:
    return any(PRIVATE.match(part) for part in module.split("."))


def _code_findings(tree: ast.AST) -> list[tuple[int, str]]:
    docs, own = _docstrings(tree), _own_keys(tree)
    found = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.Attribute):
            base = ast.unparse(node.value)
            if node.attr in UNDOCUMENTED:
                found.append((line, f"undocumented attribute {base}.{node.attr}"))
            elif (
                PRIVATE.match(node.attr)
                and base not in ("self", "cls")
                and not base.startswith(OWN_PREFIXES)
                and (base, node.attr) not in ALLOWED_ATTRIBUTES
            ):
                found.append((line, f"private attribute {base}.{node.attr}"))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) in docs or id(node) in own or node.value.startswith(OWN_PREFIXES):
                continue
            if node.value in UNDOCUMENTED:
                found.append((line, f"undocumented name as a string {node.value!r}"))
            elif (
                PRIVATE.match(node.value)
                and node.value.isidentifier()
                and node.value not in PUBLIC_CONVENTIONS
            ):
                found.append((line, f"private name as a string {node.value!r}"))
        elif isinstance(node, ast.keyword) and node.arg and PRIVATE.match(node.arg):
            found.append((line, f"private keyword argument {node.arg}="))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            found += [(line, f) for f in _import_findings(node)]
    return found


def private_uses(source: str) -> list[str]:
    """``"line: what"`` for every private API read in ``source``: in its code, and in the code
    of its docstrings' examples (doctests run too)."""
    tree = ast.parse(source)
    found = _code_findings(tree)
    parser = doctest.DocTestParser()
    for node_line, doc in _doc_nodes(tree):
        for example in parser.get_examples(doc):
            try:
                example_tree = ast.parse(example.source)
            except SyntaxError:
                continue
            line = node_line + example.lineno
            found += [(line, f"{what} (in an example)") for _, what in _code_findings(example_tree)]
    return [f"{line}: {what}" for line, what in sorted(found)]


def _doc_nodes(tree: ast.AST) -> list[tuple[int, str]]:
    nodes = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node, clean=False)
            if doc:
                nodes.append((node.body[0].lineno, doc))
    return nodes


def in_compat(path: Path) -> bool:
    """Whether ``path`` is one of the compat package's files (the fence's only opening)."""
    return path.parent == COMPAT


def package_files() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if not in_compat(p))


class TestScanner:
    @pytest.mark.parametrize(
        "snippet",
        [
            "n = buffer.storage._storage",
            "ok = isinstance(m, nn.modules.dropout._DropoutNd)",
            "ok = isinstance(m, torch.nn.modules.batchnorm._NormBase)",
            'state = {"len_storage": 0, "_sample_list": None, "_ran_out": False}',
            'gym_env = vars(env).get("_env")',
            'gym_env = env.__dict__["_env"]',
            "procs = collector.procs",
            'procs = getattr(collector, "procs", None)',
            "handles = self.collector.remote_collectors",
            "car = env.unwrapped.car",
            "ray.init(address='local', _temp_dir=path)",
            "from torchrl.collectors._single import Collector",
            "from torch.nn.modules.batchnorm import _NormBase",
            "import torch._dynamo",
            "x = torch._C._get_tracing_state()",
            "def f():\n    from tensordict._td import TensorDict",
            '"""Docs.\n\n>>> env._env.metadata\n"""',
            'def f():\n    """Docs.\n\n    Examples:\n        >>> s = storage._storage\n    """',
        ],
    )
    def test_finds_a_private_use(self, snippet):
        assert private_uses(textwrap.dedent(snippet)), snippet

    @pytest.mark.parametrize(
        "snippet",
        [
            "self._split = 3",
            'self.__dict__["_base"] = base',
            'cache = self.__dict__.setdefault("_cache", {})',
            'reset = tensordict.get("_reset", None)',
            '"""Prose may name x._storage and vars(env)["_env"]."""',
            "from torchrl_upms._utils.compat import is_dropout",
            "import torchrl_upms._utils.allocator",
            "def _step(self, tensordict):\n    return self._env_step(tensordict)",
            '_MARK = "_torchrl_upms_numpy_shim"',
            "os._exit(3)",
            "name = f'{a}_{b}'",
            'x = "__main__"',
            "hull = car_racing_hull(self.env)",
        ],
    )
    def test_passes_a_public_use(self, snippet):
        assert private_uses(textwrap.dedent(snippet)) == [], snippet

    def test_finds_the_uses_in_compat(self):
        found = "\n".join(use for path in COMPAT_FILES for use in private_uses(path.read_text()))
        for name in ("_DropoutNd", "_NormBase", "_storage", "procs", "remote_collectors"):
            assert name in found
        assert "'_env'" in found and "'_temp_dir'" in found and "unwrapped" in found


class TestFence:
    @pytest.mark.parametrize("path", package_files(), ids=lambda p: str(p.relative_to(PACKAGE)))
    def test_no_private_api_outside_compat(self, path):
        found = private_uses(path.read_text())
        assert found == [], f"move these into the package torchrl_upms/_utils/compat/: {found}"

    def test_the_opening_is_the_compat_package_alone(self):
        """The scan skips the compat package's own files and nothing else: not a file of the
        same name elsewhere, not a subfolder of it, not a file beside it."""
        skipped = sorted(p for p in PACKAGE.rglob("*.py") if in_compat(p))
        assert skipped == COMPAT_FILES and COMPAT / "__init__.py" in skipped
        assert len(skipped) >= 6  # __init__, read and one module per library
        for path in (
            PACKAGE / "_utils" / "torch_api.py",
            PACKAGE / "envs" / "compat" / "read.py",
            COMPAT / "nested" / "read.py",
            PACKAGE / "_utils" / "compat.py",
        ):
            assert not in_compat(path), path

    def test_callers_import_the_package_not_its_modules(self):
        """Outside compat, ``from torchrl_upms._utils.compat import X``: a module of it moves
        freely."""
        deep = [
            f"{path.relative_to(PACKAGE)}: {node.module}"
            for path in package_files()
            for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.ImportFrom)
            and (node.module or "").startswith("torchrl_upms._utils.compat.")
        ]
        assert deep == []

    @pytest.mark.parametrize("path", COMPAT_FILES, ids=lambda p: p.name)
    def test_compat_is_the_lowest_layer(self, path):
        """compat imports nothing of the package but its own modules, and only the standard
        library at the top (torch, torchrl and gymnasium lazily: gymnasium and ray stay
        optional)."""
        tree = ast.parse(path.read_text())
        imported = [
            a.name if isinstance(node, ast.Import) else node.module or ""
            for node in ast.walk(tree)
            if isinstance(node, (ast.Import, ast.ImportFrom))
            for a in node.names
        ]
        own = [m for m in imported if m.startswith("torchrl_upms")]
        assert all(m.startswith("torchrl_upms._utils.compat") for m in own), own
        top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        roots = {
            (a.name if isinstance(n, ast.Import) else n.module).split(".")[0]
            for n in top
            for a in n.names
        }
        assert roots <= set(sys.stdlib_module_names) | {"__future__", "torchrl_upms"}, roots

    def test_every_function_is_re_exported(self):
        """``from torchrl_upms._utils.compat import X`` for every public function of its
        modules (the callers name the package, never a module of it)."""
        modules = [p.stem for p in COMPAT_FILES if p.stem != "__init__"]
        public = {
            name
            for stem in modules
            for name, value in vars(importlib.import_module(f"{compat.__name__}.{stem}")).items()
            if inspect.isfunction(value) and value.__module__.endswith(stem)
            if not name.startswith("_")
        }
        assert public and public <= set(compat.__all__), public - set(compat.__all__)
        assert all(callable(getattr(compat, name)) for name in public)


# ------------------------------------------------------------------------- torch's layers
class TestTorchLayers:
    @pytest.mark.parametrize(
        "layer",
        [
            nn.Dropout(0.1),
            nn.Dropout1d(0.1),
            nn.Dropout2d(0.1),
            nn.Dropout3d(0.1),
            nn.AlphaDropout(0.1),
            nn.FeatureAlphaDropout(0.1),
            nn.Dropout(0.0),
        ],
        ids=lambda m: type(m).__name__,
    )
    def test_dropout(self, layer):
        assert compat.is_dropout(layer) and not compat.is_batch_or_instance_norm(layer)

    def test_every_public_dropout_of_torch(self):
        """A dropout class a torch release adds outside the base would be missed: fail then."""
        classes = [c for n, c in vars(nn).items() if "Dropout" in n and isinstance(c, type)]
        assert len(classes) >= 6
        assert all(compat.is_dropout(c.__new__(c)) for c in classes), classes

    @pytest.mark.parametrize(
        "layer",
        [
            nn.BatchNorm1d(4),
            nn.BatchNorm2d(4),
            nn.BatchNorm3d(4),
            nn.SyncBatchNorm(4),
            nn.InstanceNorm1d(4),
            nn.InstanceNorm2d(4, affine=True),
            nn.LazyBatchNorm1d(),
            nn.LazyInstanceNorm1d(),
        ],
        ids=lambda m: type(m).__name__,
    )
    def test_batch_or_instance_norm(self, layer):
        assert compat.is_batch_or_instance_norm(layer) and not compat.is_dropout(layer)

    @pytest.mark.parametrize(
        "layer",
        [nn.Linear(2, 2), nn.LayerNorm(4), nn.GroupNorm(2, 4), nn.ReLU(), nn.Sequential()],
        ids=lambda m: type(m).__name__,
    )
    def test_neither(self, layer):
        assert not compat.is_dropout(layer) and not compat.is_batch_or_instance_norm(layer)

    def test_a_missing_private_names_the_function_to_update(self):
        with pytest.raises(AttributeError, match=r"compat\.is_dropout reads it .*torch 2\.13"):
            compat.read(nn.modules.dropout, "_NoSuchBase", "torch", "is_dropout")


# ----------------------------------------------------------------------- torchrl's buffers
def buffer_of(kind: str, tmp_path: Path, max_size: int = 8) -> TensorDictReplayBuffer:
    if kind == "memory":
        storage = LazyTensorStorage(max_size)
    else:
        storage = LazyMemmapStorage(max_size, scratch_dir=tmp_path / "memmap")
    return TensorDictReplayBuffer(storage=storage, sampler=SamplerWithoutReplacement())


def rows(n: int) -> TensorDict:
    return TensorDict(
        {"obs": torch.arange(n * 3.0).reshape(n, 3), ("nested", "label"): torch.ones(n, 1)}, [n]
    )


class TestStorage:
    @pytest.mark.parametrize("kind", ["memory", "memmap"])
    def test_none_before_the_first_write(self, kind, tmp_path):
        assert compat.storage_tensordict(buffer_of(kind, tmp_path).storage) is None

    @pytest.mark.parametrize("kind", ["memory", "memmap"])
    @pytest.mark.parametrize("n", [1, 5, 8])
    def test_the_full_capacity_with_the_rows_written(self, kind, n, tmp_path):
        buffer = buffer_of(kind, tmp_path)
        buffer.extend(rows(n))
        td = compat.storage_tensordict(buffer.storage)
        assert isinstance(td, TensorDictBase) and td.batch_size == torch.Size([8])
        assert td["obs"].shape == (8, 3) and td["nested", "label"].shape == (8, 1)
        assert torch.equal(td["obs"][:n], rows(n)["obs"])
        assert td.is_memmap() == (kind == "memmap")

    def test_a_storage_without_it_names_the_function(self):
        with pytest.raises(AttributeError, match="storage_tensordict"):
            compat.storage_tensordict(object())


class TestSamplerReset:
    """Not a private API (the public ``state_dict()`` of a fresh sampler), but the reset the
    aggregated dataset relies on: it must make the sampler forget an order it drew."""

    def test_equals_a_fresh_sampler(self):
        assert dict(EMPTY_SAMPLER) == dict(SamplerWithoutReplacement().state_dict())

    @pytest.mark.parametrize("drawn", [1, 3, 5])
    def test_forgets_the_order_drawn(self, drawn, tmp_path):
        gen = torch.Generator().manual_seed(0)
        used = TensorDictReplayBuffer(
            storage=LazyTensorStorage(16), sampler=SamplerWithoutReplacement(), generator=gen
        )
        used.extend(rows(6))
        for _ in range(drawn):
            used.sample(1)
        used.sampler.load_state_dict(EMPTY_SAMPLER)
        state = gen.get_state()
        after = used.sample(6)["obs"]
        fresh_gen = torch.Generator()
        fresh_gen.set_state(state)
        fresh = TensorDictReplayBuffer(
            storage=LazyTensorStorage(16), sampler=SamplerWithoutReplacement(), generator=fresh_gen
        )
        fresh.extend(rows(6))
        assert torch.equal(after, fresh.sample(6)["obs"])  # a whole new epoch, in order


# -------------------------------------------------------------------- torchrl's collectors
def pendulum_collector(num_collectors: int):
    return Collector(
        functools.partial(GymEnv, "Pendulum-v1"),
        None,
        frames_per_batch=2 * num_collectors,
        total_frames=-1,
        backend="process",
        num_collectors=num_collectors,
        sync=True,
    )


class TestCollectors:
    @pytest.mark.e2e
    @pytest.mark.timeout(120)
    def test_worker_processes_of_a_process_collector(self):
        collector = pendulum_collector(num_collectors=1)
        try:
            procs = compat.collector_worker_processes(collector)
            assert len(procs) == 1 and isinstance(procs[0], multiprocessing.process.BaseProcess)
            assert procs[0].is_alive() and procs[0].pid is not None
        finally:
            collector.shutdown()
        assert not procs[0].is_alive()

    def test_a_direct_collector_has_none(self):
        collector = Collector(GymEnv("Pendulum-v1"), None, frames_per_batch=2, total_frames=2)
        try:
            with pytest.raises(AttributeError, match="collector_worker_processes"):
                compat.collector_worker_processes(collector)
        finally:
            collector.shutdown()

    def test_ray_collector_has_its_remote_collectors(self):
        """Checked on the class (a live RayCollector needs the ray extra and a cluster:
        tests/test_backends.py runs one)."""
        attribute = inspect.getattr_static(RayCollector, "remote_collectors")
        assert isinstance(attribute, property)


# -------------------------------------------------------------------------- wrapped envs
class TestWrappedEnv:
    def test_a_gym_env_wraps_its_gymnasium_env(self):
        import gymnasium

        env = GymEnv("Pendulum-v1")
        inner = compat.wrapped_env(env)
        assert isinstance(inner, gymnasium.Env) and inner.metadata["render_fps"] == 30
        assert inner.unwrapped.spec.id == "Pendulum-v1"

    def test_its_render_mode(self):
        env = GymEnv("Pendulum-v1", render_mode="rgb_array")
        assert compat.wrapped_env(env).render_mode == "rgb_array"

    @pytest.mark.parametrize(
        "make",
        [
            lambda: TransformedEnv(GymEnv("Pendulum-v1")),
            lambda: LaneFollowingEnv(num_envs=1, obs="state", seed=0),
            lambda: object.__new__(type("Slotted", (), {"__slots__": ()})),
        ],
        ids=["transformed", "native", "no-dict"],
    )
    def test_none_where_none_is_wrapped(self, make):
        assert compat.wrapped_env(make()) is None


@pytest.mark.box2d
@pytest.mark.skipif(importlib.util.find_spec("Box2D") is None, reason="Box2D is not installed")
class TestCarRacing:
    @pytest.fixture
    def env(self):
        import gymnasium

        env = gymnasium.make("CarRacing-v3")
        env.reset(seed=0)
        yield env
        env.close()

    def test_track(self, env):
        track = compat.car_racing_track(env)
        assert len(track) > 100 and all(len(tile) == 4 for tile in track)

    def test_hull(self, env):
        hull = compat.car_racing_hull(env)
        x, y = hull.position
        assert all(math.isfinite(float(v)) for v in (x, y, hull.angle))
        assert len(tuple(hull.linearVelocity)) == 2

    def test_tiles_visited(self, env):
        before = compat.car_racing_tiles_visited(env)
        assert isinstance(before, int) and 0 <= before <= len(compat.car_racing_track(env))


class TestGymnasiumErrors:
    @pytest.mark.parametrize(
        "function, name",
        [
            (compat.car_racing_track, "track"),
            (compat.car_racing_hull, "car"),
            (compat.car_racing_tiles_visited, "tile_visited_count"),
        ],
    )
    def test_another_env_names_what_it_lacks(self, function, name):
        import gymnasium

        with pytest.raises(
            AttributeError, match=rf"PendulumEnv has no '{name}'.*{function.__name__}"
        ):
            function(gymnasium.make("Pendulum-v1"))


# ---------------------------------------------------------------------------------- ray
class TestRay:
    @pytest.mark.parametrize("temp_dir", ["/tmp/ray-a", None])
    def test_options(self, temp_dir):
        expected = {} if temp_dir is None else {"_temp_dir": temp_dir}
        assert compat.ray_temp_dir_options(temp_dir) == expected

    @pytest.mark.ray
    @pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed")
    def test_ray_init_takes_it(self):
        # ray.init reads it from **kwargs (an unknown keyword is an error there): start a real
        # local Ray and find its session under the directory asked for.
        import tempfile

        import ray

        root = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))  # short: Ray's unix sockets
        ray.init(num_cpus=1, include_dashboard=False, **compat.ray_temp_dir_options(str(root)))
        try:
            assert any(p.name.startswith("session") for p in root.iterdir())
        finally:
            ray.shutdown()


# ------------------------------------------------------------------ argparse's parser state
class TestArgparse:
    def test_actions_and_defaults_of_a_real_parser(self):
        import argparse

        from torchrl_upms._utils.compat import parser_actions, parser_defaults

        parser = argparse.ArgumentParser()
        parser.add_argument("--x", default=argparse.SUPPRESS)
        parser.set_defaults(y=3)
        assert [a.dest for a in parser_actions(parser)] == ["help", "x"]
        parser_defaults(parser)["y"] = 4  # the live mapping
        assert parser.parse_args([]).y == 4
