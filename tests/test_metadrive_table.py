"""The MetaDrive table of the stored runs (``benchmarks/metadrive_table.py --table-only``):
expert labels beside takeover steps. Reads the stored runs only, so it needs no MetaDrive."""

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
STORED = BENCHMARKS / "metadrive"


def stored_labels(run: str) -> int:
    """The teacher's queries of one stored run, summed from its ``metrics.csv`` here."""
    with (STORED / run / "metrics.csv").open(newline="") as handle:
        return sum(int(row["interventions"]) for row in csv.DictReader(handle))


def table_rows(out: Path) -> dict[str, dict[str, str]]:
    """``table.md`` as {rule: {column: cell}}."""
    lines = (out / "table.md").read_text().splitlines()
    head = [cell.strip() for cell in lines[0].strip("|").split("|")]
    rows = [[cell.strip() for cell in line.strip("|").split("|")] for line in lines[2:]]
    return {row[0]: dict(zip(head, row, strict=True)) for row in rows}


class TestExpertLabelsColumn:
    @pytest.mark.parametrize(
        ("rule", "labels", "takeover"),
        [("hg-dagger", "14719", "14719"), ("upms-ne", "19606", "11659")],
    )
    def test_labels_beside_takeover_steps(self, tmp_path, rule, labels, takeover):
        shutil.copy(STORED / "expert.json", tmp_path / "expert.json")
        shutil.copytree(STORED / f"{rule}-seed0", tmp_path / f"{rule}-seed0")
        command = [sys.executable, str(BENCHMARKS / "metadrive_table.py"), "--rules", rule,
                   "--seeds", "0", "--table-only", "--out", str(tmp_path)]  # fmt: skip
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        row = table_rows(tmp_path)[rule]
        assert row["expert labels"] == labels == str(stored_labels(f"{rule}-seed0"))
        assert row["takeover steps"] == takeover
        assert table_rows(tmp_path)["expert alone (ceiling)"]["expert labels"] == "-"

    def test_stored_table_has_the_column(self):
        rows = table_rows(STORED)
        assert rows["hg-dagger"]["expert labels"] == rows["hg-dagger"]["takeover steps"]
        assert rows["upms-ne"]["expert labels"] == "18840 +- 692"
        assert rows["upms-ne"]["takeover steps"] == "11270 +- 314"
