"""The README's and the guides' code examples run as written (the tutorials' pages:
tests/test_tutorials.py)."""

import os
import re
from pathlib import Path

import pytest

from torchrl_upms.trainers.algorithms import REGISTRY

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
GUIDES = sorted((ROOT / "docs" / "guides").glob("*.md"))


def blocks(page: Path) -> list[str]:
    """The page's ``python`` blocks."""
    return re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)


BLOCKS = [
    (f"{page.relative_to(ROOT)} block {i}", code)
    for page in [README, *GUIDES]
    for i, code in enumerate(blocks(page))
]
README_LINES = 250  # a front door: what it is, the quickstart, the command line, one snippet


def test_readme_is_a_front_door():
    assert blocks(README), "the README shows one collector snippet"
    assert len(README.read_text().splitlines()) <= README_LINES


def test_every_guide_is_on_the_site():
    index = (ROOT / "docs" / "index.md").read_text()
    assert GUIDES and all(f"guides/{page.stem}\n" in index for page in GUIDES)


@pytest.mark.parametrize("name, code", BLOCKS, ids=[name for name, _ in BLOCKS])
def test_block_runs(name, code, tmp_path):
    cwd = os.getcwd()
    registered = dict(REGISTRY)  # a block may register an algorithm: keep the registry as is
    os.chdir(tmp_path)  # the examples may write under runs/
    try:
        exec(compile(code, name, "exec"), {})
    finally:
        os.chdir(cwd)
        REGISTRY.clear()
        REGISTRY.update(registered)


def test_quickstart_test_command_is_the_ci_command():
    ci = (README.parent / ".ci" / "run").read_text()
    command = (
        'python -m pytest -n auto -m "not slow and not e2e" --doctest-modules tests torchrl_upms'
    )
    assert command in README.read_text() and command in ci
    # ... after the same install: the README's test line installs the extras CI's first venv does
    install = re.search(r'pip install --quiet -e "(\.\[[a-z,]+\])"', ci).group(1)
    assert f'pip install -e "{install}" && {command}' in README.read_text()
