"""The README's code examples run as written."""

import os
import re
from pathlib import Path

import pytest

from torchrl_upms.trainers.registry import REGISTRY

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_block_runs(index, tmp_path):
    cwd = os.getcwd()
    registered = dict(REGISTRY)  # a block may register an algorithm: keep the registry as is
    os.chdir(tmp_path)  # the examples may write under runs/
    try:
        exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), {})
    finally:
        os.chdir(cwd)
        REGISTRY.clear()
        REGISTRY.update(registered)


def test_quickstart_test_command_is_the_ci_command():
    ci = (README.parent / ".ci" / "run").read_text()
    command = 'python -m pytest -m "not slow" --doctest-modules tests torchrl_upms'
    assert command in README.read_text() and command in ci
    # ... after the same install: the README's test line installs the extras CI's first venv does
    install = re.search(r'pip install --quiet -e "(\.\[[a-z,]+\])"', ci).group(1)
    assert f'pip install -e "{install}" && {command}' in README.read_text()
