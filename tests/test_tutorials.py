"""The site's tutorials run as written: each page's ``python`` blocks, in order, as one script
in a fresh process (in a folder of its own: they write under ``runs/``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e  # fresh processes: CI runs them (-m e2e)

ROOT = Path(__file__).resolve().parent.parent
PAGES = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
TUTORIALS = ("collector", "train", "teach", "rule", "env", "export")


def script(page: Path) -> str:
    """The page's ``python`` blocks, joined in order."""
    return "\n".join(re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S))


class TestTutorials:
    def test_every_tutorial_is_on_the_site(self):
        assert [p.stem for p in PAGES] == sorted(TUTORIALS)
        index = (ROOT / "docs" / "index.md").read_text()
        for name in TUTORIALS:
            assert f"tutorials/{name}\n" in index

    @pytest.mark.parametrize("page", PAGES, ids=[p.stem for p in PAGES])
    def test_the_page_runs(self, page, tmp_path):
        code = script(page)
        assert code, f"{page.name} has no python block"
        env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy"}
        done = subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert done.returncode == 0, f"{page.name}:\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
