"""The MetaDrive table of the stored runs (``benchmarks/metadrive_table.py --table-only``):
expert labels beside takeover steps; and the simulator's semantics as named arguments and
recipe flags, checked before MetaDrive is built. Needs no MetaDrive (the simulator side is in
``test_metadrive_protocol.py``)."""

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
        [
            ("hg-dagger", "14719", "14719"),
            ("upms-ne", "19606", "11659"),
            ("hg-dagger@haco", "21107", "21107"),  # a rule under its reference's flags
        ],
    )
    def test_labels_beside_takeover_steps(self, tmp_path, rule, labels, takeover):
        shutil.copy(STORED / "expert.json", tmp_path / "expert.json")
        shutil.copytree(STORED / f"{rule}-seed0", tmp_path / f"{rule}-seed0")
        command = [
            sys.executable,
            str(BENCHMARKS / "metadrive_table.py"),
            "--rules",
            rule,
            "--seeds",
            "0",
            "--table-only",
            "--out",
            str(tmp_path),
        ]
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        row = table_rows(tmp_path)[rule]
        assert row["expert labels"] == labels == str(stored_labels(f"{rule}-seed0"))
        assert row["takeover steps"] == takeover
        assert table_rows(tmp_path)["expert alone (ceiling)"]["expert labels"] == "-"

    def test_an_unknown_variant_exits_2(self, tmp_path):
        command = [sys.executable, str(BENCHMARKS / "metadrive_table.py"), "--rules"]
        command += ["hg-dagger@hacoo", "--table-only", "--out", str(tmp_path / "out")]
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
        assert done.returncode == 2 and "hg-dagger@hacoo" in done.stderr
        assert not (tmp_path / "out").exists()

    def test_stored_table_has_the_column(self):
        rows = table_rows(STORED)
        assert rows["hg-dagger"]["expert labels"] == rows["hg-dagger"]["takeover steps"]
        assert rows["upms-ne"]["expert labels"] == "18840 +- 692"
        assert rows["upms-ne"]["takeover steps"] == "11270 +- 314"


class TestSimulatorSemanticsArguments:
    """The named semantics are checked before MetaDrive is touched (no MetaDrive needed)."""

    @pytest.mark.parametrize("static", [True, False])
    def test_static_traffic_object_in_the_config(self, static):
        from torchrl_upms.envs.metadrive import metadrive_config

        assert (
            metadrive_config("test", static_traffic_object=static)["static_traffic_object"]
            is static
        )

    def test_default_is_metadrive_043s(self):
        from torchrl_upms.envs.metadrive import STATIC_TRAFFIC_OBJECT, metadrive_config

        assert STATIC_TRAFFIC_OBJECT is True and metadrive_config()["static_traffic_object"] is True

    @pytest.mark.parametrize(
        ("kwargs", "error", "match"),
        [
            ({"static_traffic_object": "no"}, TypeError, "static_traffic_object must be a bool"),
            ({"static_traffic_object": 0}, TypeError, "static_traffic_object must be a bool"),
            ({"out_of_road": "lane"}, ValueError, "out_of_road='lane' is not one of"),
        ],
    )
    def test_bad_arguments(self, kwargs, error, match):
        from torchrl_upms.envs.metadrive import make_metadrive_env

        with pytest.raises(error, match=match):
            make_metadrive_env("train", **kwargs)

    @pytest.mark.parametrize(
        ("flags", "named"),
        [
            (["--static-traffic-object", "no"], "--static-traffic-object"),
            (["--static-traffic-object", "False"], "--static-traffic-object"),
            (["--out-of-road", "lane"], "--out-of-road"),
        ],
    )
    def test_bad_flags_exit_2_and_write_nothing(self, flags, named, tmp_path, capsys):
        from torchrl_upms.cli.recipes import metadrive as recipe

        with pytest.raises(SystemExit) as stop:
            recipe.main([*flags, "--out", str(tmp_path / "out")])
        assert stop.value.code == 2 and named in capsys.readouterr().err
        assert not (tmp_path / "out").exists()

    @pytest.mark.parametrize(
        ("flags", "expected"),
        [
            ([], {"static_traffic_object": True, "out_of_road": "protocol"}),
            (
                ["--static-traffic-object", "false", "--out-of-road", "route"],
                {"static_traffic_object": False, "out_of_road": "route"},
            ),
        ],
    )
    def test_flags_name_the_semantics(self, flags, expected):
        from torchrl_upms.cli.recipes import metadrive as recipe

        assert recipe.simulator_semantics(recipe.make_parser().parse_args(flags)) == expected
