"""The command answers ``--help``, ``--version`` and argument errors before torch is imported:
the package's face is lazy, and a recipe's or a command's parser is read from its cache
(:mod:`torchrl_upms.cli.parser_cache`), the same parser as the recipe's own."""

import argparse
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_upms.cli.main import RECIPES
from torchrl_upms.cli.parser_cache import CACHE_ENV, load, store

ROOT = Path(__file__).resolve().parents[1]
PROG = "torchrl-upms"
# (prog, module, defaults) of every parser the command caches.
PARSERS = [
    *[(f"{PROG} train {name}", module, None) for name, module in RECIPES.items()],
    (f"{PROG} teach", RECIPES["lane"], {"teacher": "human"}),
    *[(f"{PROG} {c}", f"torchrl_upms.cli.{c}_cmd", None) for c in ("eval", "inspect", "export")],
]
RUN = """
import sys
from torchrl_upms.cli.main import main
try:
    main(sys.argv[1:])
    code = 0
except SystemExit as exit_:
    code = exit_.code
print(f"exit {code}; torch imported: {'torch' in sys.modules}")
"""


def make(module: str, prog: str, defaults) -> argparse.ArgumentParser:
    make_parser = importlib.import_module(module).make_parser
    return make_parser(prog) if defaults is None else make_parser(prog, defaults)


@pytest.fixture(scope="module")
def cached(tmp_path_factory):
    """Every parser of the command cached in a folder of this module's (as a first run does)."""
    folder = tmp_path_factory.mktemp("parsers")
    for prog, module, defaults in PARSERS:
        try:
            parser = make(module, prog, defaults)
        except (ImportError, AttributeError, TypeError):  # a recipe whose parser is made
            continue  # another way: the command parses it after the imports
        assert store(parser, prog, defaults, folder=folder), prog
    return folder


class TestCachedParsers:
    @pytest.mark.parametrize("prog,module,defaults", PARSERS, ids=[p[0] for p in PARSERS])
    def test_the_cached_parser_is_the_recipe_s(self, cached, prog, module, defaults):
        loaded = load(prog, defaults, folder=cached)
        if loaded is None:
            pytest.skip(f"{module} has no make_parser(prog, defaults): not cached")
        real = make(module, prog, defaults)
        assert loaded.format_help() == real.format_help()
        for argv in ([], ["--seed", "3"]) if "train" in prog or "teach" in prog else ([],):
            try:
                assert vars(loaded.parse_known_args(argv)[0]) == vars(
                    real.parse_known_args(argv)[0]
                )
            except SystemExit:  # a command whose flags are required: both refuse
                with pytest.raises(SystemExit):
                    real.parse_known_args(argv)

    def test_a_parser_of_another_state_is_not_read(self, cached):
        prog, module, _ = PARSERS[0]
        assert load(prog, {"teacher": "human"}, folder=cached) is None  # other defaults
        assert load(prog, None, folder=cached / "empty") is None


class TestNoTorchBeforeWork:
    @pytest.mark.e2e
    @pytest.mark.parametrize(
        "argv,code",
        [
            (["--version"], 0),
            (["--help"], 0),
            (["fly"], 2),
            (["train", "lane", "--horizon", "abc"], 2),
            (["train", "lane", "--help"], 0),
            (["train", "pendulum", "--episodes", "0"], 2),
            (["teach", "--horizon", "abc"], 2),
            (["eval", "--help"], 0),
            (["inspect", "--run", ".", "--plot", "a.txt"], 2),
            (["export", "--run", ".", "--out", "x", "--format", "csv"], 2),
        ],
    )
    def test_answered_without_importing_torch(self, cached, tmp_path, argv, code):
        env = {**os.environ, CACHE_ENV: str(cached), "PYTHONPATH": str(ROOT)}
        done = subprocess.run(
            [sys.executable, "-c", RUN, *argv],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.stdout.splitlines()[-1] == f"exit {code}; torch imported: False", (
            done.stdout[-2000:] + done.stderr[-2000:]
        )
        if code == 2:
            assert "error:" in done.stderr and "Traceback" not in done.stderr
