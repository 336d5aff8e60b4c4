"""The MetaDrive protocol: the unseen test maps one by one, the top-down view, the recipe
(``torchrl-upms train metadrive``) and ``teach --env metadrive`` (the metadrive extra)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("metadrive", reason="MetaDrive (the metadrive extra) is not installed")
pytestmark = [pytest.mark.metadrive, pytest.mark.timeout(600)]

from torchrl_upms import keys  # noqa: E402
from torchrl_upms.cli import main as cli  # noqa: E402
from torchrl_upms.cli.recipes import metadrive as recipe  # noqa: E402
from torchrl_upms.data.learner_io import load_learner  # noqa: E402
from torchrl_upms.envs import metadrive as md  # noqa: E402
from torchrl_upms.envs import metadrive_eval as md_eval  # noqa: E402
from torchrl_upms.envs.metadrive_expert import make_metadrive_teacher  # noqa: E402
from torchrl_upms.human.view import find_render  # noqa: E402

EXPERT = dict(action_key=keys.TEACHER_ACTION)


class TestTestMaps:
    @pytest.mark.parametrize("scenario", [1000, 1049])
    def test_a_map_by_its_seed(self, scenario):
        env = md.make_metadrive_gym_env("test")
        try:
            first, _ = env.reset(options={"scenario": scenario})
            assert env.scenario == scenario
            env.reset(options={"scenario": 1000 if scenario != 1000 else 1001})
            again, _ = env.reset(options={"scenario": scenario})
            np.testing.assert_array_equal(first["observation"], again["observation"])
        finally:
            env.close()

    @pytest.mark.parametrize("scenario", [999, 1050, 100])
    def test_a_map_outside_the_split(self, scenario):
        env = md.make_metadrive_gym_env("test")
        try:
            with pytest.raises(ValueError, match=r"options\['scenario'\]=.*\[1000, 1050\)"):
                env.reset(options={"scenario": scenario})
        finally:
            env.close()

    def test_rows_repeat_whatever_the_workers(self):
        expert = make_metadrive_teacher(always=True)
        one = md_eval.evaluate_on_maps(expert, num_maps=3, workers=1, horizon=40, **EXPERT)
        two = md_eval.evaluate_on_maps(expert, num_maps=3, workers=2, horizon=40, **EXPERT)
        assert one == two
        assert [r["map"] for r in one] == [1000, 1001, 1002]
        assert all(r["steps"] <= 40 for r in one) and all(r["steps"] > 0 for r in one)
        summary = md_eval.summarize(one)
        assert summary["maps"] == 3 and 0.0 <= summary["success_rate"] <= 1.0
        assert summary["episodic_cost"] == pytest.approx(np.mean([r["cost"] for r in one]))

    @pytest.mark.parametrize("num_maps", [0, 51])
    def test_bad_map_count(self, num_maps):
        with pytest.raises(ValueError, match="num_maps"):
            md_eval.split_maps("test", num_maps)

    def test_nothing_to_summarize(self):
        with pytest.raises(ValueError, match="no episode"):
            md_eval.summarize([])


class TestTopDownView:
    def test_the_live_view_finds_the_frame(self):
        env = md.make_metadrive_env("train", seed=0, render_mode="rgb_array")
        try:
            td = env.reset()
            env.rand_step(td)
            frame = np.asarray(find_render(env)())
            assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
            assert frame.std() > 0  # the map and the cars, not a blank frame
        finally:
            env.close()

    def test_render_needs_the_mode(self):
        env = md.make_metadrive_gym_env("train")
        with pytest.raises(ValueError, match="render_mode='rgb_array'"):
            env.render()

    def test_unknown_render_mode(self):
        with pytest.raises(ValueError, match="render_mode='human'"):
            md.make_metadrive_gym_env("train", render_mode="human")


SHORT = ["--episodes", "1", "--horizon", "16", "--num-envs", "2", "--test-maps", "2"]


class TestRecipe:
    def test_short_run(self, tmp_path, capsys):
        recipe.main([*SHORT, "--algorithm", "hg-dagger,upms", "--out", str(tmp_path)])
        printed = capsys.readouterr().out
        assert "| expert (ceiling) |" in printed and "| upms |" in printed
        result = json.loads((tmp_path / "test_maps.json").read_text())
        assert result["expert"]["test_maps"] == 2
        for name in ("hg-dagger", "upms"):
            run = result["runs"][name]
            assert run["frames"] == 2 * 16 and run["takeover_steps"] <= run["frames"]
            assert 0.0 <= run["test_success_rate"] <= 1.0 and run["test_episodic_cost"] >= 0
            assert (tmp_path / "checkpoints" / f"{name}-seed0" / "learner.pt").is_file()
            assert [r["map"] for r in result["maps"][name]] == [1000, 1001]
        with open(tmp_path / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
        assert [r["test_success_rate"] != "" for r in rows] == [True, True]  # last episode

    @pytest.mark.parametrize(
        "flags, named",
        [
            (["--test-maps", "51"], "--test-maps"),
            (["--free-level", "1.0"], "--free-level"),
            (["--eval-workers", "0"], "--eval-workers"),
            (["--test-maps", "x"], "--test-maps"),
            (["--num-envs", "0"], "--num-envs"),
            (["--algorithm", "nope"], "nope"),
            (["--static-traffic-object", "no"], "--static-traffic-object"),
            (["--out-of-road", "lane"], "--out-of-road"),
            (["--learner", "lstm"], "--learner"),
            (["--members", "1"], "--members"),
            (["--refit", "again"], "--refit"),
            (["--teacher-episodes", "0"], "--teacher-episodes"),
            (["--fit-every", "0"], "--fit-every"),
        ],
    )
    def test_bad_flags_exit_2(self, flags, named, tmp_path, capsys):
        with pytest.raises(SystemExit) as stop:
            recipe.main([*flags, "--out", str(tmp_path / "out")])
        assert stop.value.code == 2
        assert named in capsys.readouterr().err
        assert not (tmp_path / "out").exists()

    def test_hg_dagger_as_its_reference_runs_it(self, tmp_path):
        """The warm start, the rounds and a fresh ensemble each round (benchmarks/
        metadrive_table.py's ``hg-dagger@haco``), short."""
        flags = ["--episodes", "3", "--horizon", "8", "--num-envs", "2", "--test-maps", "1"]
        flags += ["--learner", "ensemble", "--members", "3", "--teacher-episodes", "2"]
        flags += ["--refit", "scratch", "--epochs", "1", "--no-expert-test"]
        recipe.main([*flags, "--algorithm", "hg-dagger", "--out", str(tmp_path)])
        with open(tmp_path / "metrics.csv") as f:
            rows = [r for r in csv.DictReader(f) if r["episode"] != ""]
        assert [int(r["teacher_steps"]) for r in rows[:2]] == [16, 16]  # the warm start
        assert [r["loss"] != "" for r in rows] == [False, True, True]  # fitted from episode 1
        run = tmp_path / "checkpoints" / "hg-dagger-seed0"
        config = json.loads((run / "config.json").read_text())
        assert config["learner"]["factory"].endswith("make_ensemble_learner")
        assert (
            config["trainer"]["refit"] == "scratch" and config["trainer"]["teacher_episodes"] == 2
        )
        learner = load_learner(run)
        assert learner.num_members == 3

    def test_teach_with_a_simulated_human(self, tmp_path, capsys):
        cli.main(
            [
                "teach",
                "--env",
                "metadrive",
                "--teacher",
                "simulated-human",
                "--episodes",
                "2",
                "--horizon",
                "16",
                "--num-envs",
                "1",
                "--test-maps",
                "0",
                "--out",
                str(tmp_path),
            ]
        )
        result = json.loads((tmp_path / "test_maps.json").read_text())
        run = result["runs"]["upms"]
        assert run["frames"] == 2 * 16 and run["takeover_steps"] >= 16  # episode 0: the teacher
        assert "test_success_rate" not in run and result["expert"] == {}

    def test_teach_unknown_env(self, capsys):
        with pytest.raises(SystemExit) as stop:
            cli.main(["teach", "--env", "mars"])
        assert stop.value.code == 2 and "--env" in capsys.readouterr().err


class TestSimulatorSemantics:
    """``static_traffic_object`` and the out-of-road test reach the built ``SafeMetaDriveEnv``."""

    @pytest.mark.parametrize("static", [True, False])
    def test_static_traffic_object_reaches_metadrive(self, static):
        env = md.make_metadrive_gym_env("train", static_traffic_object=static)
        try:
            env.reset(options={"scenario": 100})
            assert env.simulator.config["static_traffic_object"] is static
            assert env.simulator.engine.global_config["static_traffic_object"] is static
        finally:
            env.close()

    def test_recipe_flags_reach_the_env_factory(self):
        flags = ["--static-traffic-object", "false", "--out-of-road", "route"]
        semantics = recipe.simulator_semantics(recipe.make_parser().parse_args(flags))
        env = md.make_metadrive_gym_env("test", **semantics)
        try:
            env.reset(options={"scenario": 1000})
            assert env.simulator.config["static_traffic_object"] is False
            assert type(env.simulator).__name__ == "RouteOnlySafeMetaDriveEnv"
        finally:
            env.close()

    def test_route_only_leaves_the_road_later(self):
        """Full left lock on map 100: the protocol's test (off the lane or the sidewalk too)
        ends the episode before EGPO's (off the route only)."""
        steps = {}
        for rule in OUT_OF_ROAD:
            env = md.make_metadrive_gym_env("train", out_of_road=rule)
            try:
                env.reset(options={"scenario": 100})
                for steps[rule] in range(1, 301):
                    _, _, terminated, truncated, info = env.step(np.array([1.0, 1.0], "float32"))
                    if terminated or truncated:
                        break
                assert info["out_of_road"] and info["cost"] == 1.0
            finally:
                env.close()
        assert steps["protocol"] < steps["route"] < 300


OUT_OF_ROAD = ("protocol", "route")
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def run_script(name: str, *args: str) -> subprocess.CompletedProcess:
    """A benchmark script run as a user runs it (its folder first on ``sys.path``)."""
    command = [sys.executable, str(BENCHMARKS / name), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=540)


class TestBenchmarkScripts:
    """The table and the refit, run as scripts: their folder (``benchmarks/``, where the
    table's outputs live) must not shadow the ``metadrive`` package in the test-map workers."""

    def test_table_then_refit(self, tmp_path):
        out = tmp_path / "table"
        flags = ["--episodes", "1", "--horizon", "16", "--num-envs", "1", "--test-maps", "1"]
        table = run_script(
            "metadrive_table.py",
            "--rules",
            "hg-dagger",
            "--seeds",
            "0",
            *flags,
            "--eval-workers",
            "1",
            "--out",
            str(out),
        )
        assert table.returncode == 0, table.stderr[-3000:]
        assert json.loads((out / "expert.json").read_text())["summary"]["test_maps"] == 1
        assert "| hg-dagger | 1 |" in (out / "table.md").read_text()
        run = json.loads((out / "hg-dagger-seed0" / "test_maps.json").read_text())
        trained = run["runs"]["hg-dagger"]
        # endings.md: the one test map's episode ends one way (a 1 in one of the five ending
        # columns); an arrival counts where the expert's own episode arrived or did not
        endings = (out / "endings.md").read_text().splitlines()
        row = next(line for line in endings if line.startswith("| hg-dagger | 1 |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2] == "1" and sorted(cells[3:8]) == ["0", "0", "0", "0", "1"]
        arrived = int(trained["test_success_rate"])
        assert cells[3] == str(arrived) and int(cells[8]) + int(cells[9]) == arrived
        assert int(cells[10]) <= int(cells[5])  # stuck on an object where the expert is too

        refits = tmp_path / "refit.json"
        refit = run_script(
            "metadrive_refit.py",
            str(out / "hg-dagger-seed0" / "checkpoints" / "hg-dagger-seed0"),
            "--epochs",
            "1",
            "2",
            "--test-maps",
            "1",
            "--eval-workers",
            "1",
            "--out",
            str(refits),
        )
        assert refit.returncode == 0, refit.stderr[-3000:]
        result = json.loads(refits.read_text())
        assert result["as_trained"]["success_rate"] == trained["test_success_rate"]
        assert [r["epochs"] for r in result["refits"]] == [1, 2]
        for row in result["refits"]:
            assert row["rows"] == 16 and row["maps"] == 1  # the one episode's teacher rows
            assert 0.0 <= row["success_rate"] <= 1.0 and row["loss"] > 0

    def test_refit_of_a_folder_without_a_dataset(self, tmp_path):
        (tmp_path / "config.json").write_text("{}")
        refit = run_script("metadrive_refit.py", str(tmp_path), "--test-maps", "1")
        assert refit.returncode != 0
        assert "No aggregated dataset" in refit.stderr and str(tmp_path) in refit.stderr

    @pytest.mark.parametrize("flags", [["--epochs", "0"], ["--test-maps", "51"], ["--lr", "-1"]])
    def test_refit_bad_flags_exit_2(self, flags, tmp_path):
        refit = run_script("metadrive_refit.py", str(tmp_path), *flags)
        assert refit.returncode == 2 and flags[0] in refit.stderr, refit.stderr[-2000:]
