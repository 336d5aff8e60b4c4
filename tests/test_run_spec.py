"""The run spec: one typed tree per run, checked when built, written once as config.json and read
back (load_learner, eval, inspect, --resume); the builder that turns it into the trainer's
parts; the trainer over built parts."""

import ast
import copy
import csv
import json
from pathlib import Path

import pytest
import torch

from torchrl_upms.cli.recipes import cart_pole, lane, pendulum
from torchrl_upms.cli.training_recipe import make_parser
from torchrl_upms.config import TrainerConfig
from torchrl_upms.data.run_builder import RunExistsError, build_trainer
from torchrl_upms.data.scoring import score
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.record.loggers import make_logger
from torchrl_upms.run_spec import (
    AlgorithmSpec,
    EvaluationSpec,
    FleetSpec,
    Recipe,
    RunSpec,
    TeacherSpec,
    protocol_differences,
)
from torchrl_upms.trainers.run_files import RunMismatchError, read_run_spec
from torchrl_upms.trainers.trainer import InteractiveTrainer
from torchrl_upms.trainers.trainer_parts import TrainerParts, make_parts

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_upms"
PENDULUM = ["--episodes", "1", "--horizon", "16", "--epochs", "1", "--num-envs", "2"]


def spec_of(recipe, flags, out, algorithm="upms", seed=0):
    """The spec a recipe makes from its flags (its probe of the env's specs where it has one),
    on a copy of the recipe (a command's state is its own)."""
    recipe = copy.copy(recipe)
    args = make_parser(recipe, "train", None).parse_args(flags)
    args.algorithms = [algorithm]
    return recipe.spec(args, algorithm, seed, Path(out))


def small_spec(tmp_path, **trainer) -> RunSpec:
    return RunSpec(
        algorithm=AlgorithmSpec("upms-ne"),
        env=Recipe(
            "torchrl_upms.envs.make.make_env",
            {"kind": "lane", "map_name": "udem1", "num_envs": 2, "obs": "state", "seed": 0},
        ),
        learner=Recipe("torchrl_upms.modules.models.make_state_learner", {"obs_dim": 7}),
        teacher=TeacherSpec(Recipe("torchrl_upms.envs.make.make_teacher", {})),
        trainer=TrainerConfig(
            **{
                "episodes": 2,
                "horizon": 16,
                "epochs": 1,
                "progress": False,
                "log_dir": str(tmp_path / "logs"),
                "checkpoint_dir": str(tmp_path / "run"),
                **trainer,
            }
        ),
    )


class TestTheTree:
    @pytest.mark.parametrize(
        "recipe, flags",
        [
            (lane.RECIPE, ["--obs", "state", "--episodes", "2"]),
            (lane.RECIPE, ["--fleet-robots", "4", "--fleet-teachers", "2", "--obs", "state"]),
            (pendulum.RECIPE, PENDULUM),
            (cart_pole.RECIPE, ["--index-actions"]),
        ],
    )
    def test_every_recipe_s_spec_reads_back_as_written(self, recipe, flags, tmp_path):
        if "--fleet-robots" in flags:  # the flags' checks set num_envs and the priority's params
            args = lane.parse_args([*flags, "--out", str(tmp_path)])
            spec = recipe.spec(args, "upms", 0, tmp_path)
        else:
            spec = spec_of(recipe, flags, tmp_path)
        data = json.loads(json.dumps(spec.to_json()))
        again = RunSpec.from_json(data)
        assert again.to_json() == data
        assert again.trainer == spec.trainer and again.teacher == spec.teacher

    @pytest.mark.parametrize(
        "node, value, named",
        [
            ("trainer", {"horizon": 0}, "trainer: TrainerConfig.horizon must be >= 1, got 0."),
            ("trainer", {"horizn": 8}, "trainer: unknown fields ['horizn']"),
            (
                "evaluation",
                {"env": {"factory": "f", "kwargs": {}}, "horizon": 8, "seeds": []},
                "evaluation: EvaluationSpec.seeds must hold one seed at least",
            ),
            (
                "teacher",
                {"script": {"factory": "f", "kwargs": {}}, "kind": "robot"},
                "teacher: TeacherSpec.kind='robot' is not one of",
            ),
            ("fleet", {"robots": 2, "teachers": 3}, "fleet: FleetSpec.teachers must be in [1, 2]"),
            ("optimizer", {"name": "sgd"}, "optimizer: OptimizerSpec.name='sgd' is not one of"),
            ("learner", {"factory": "", "kwargs": {}}, "learner: Recipe.factory must name"),
        ],
    )
    def test_a_bad_field_is_named_by_its_path(self, tmp_path, node, value, named):
        data = small_spec(tmp_path).to_json()
        data[node] = value
        with pytest.raises(ValueError) as err:
            RunSpec.from_json(data)
        assert named in str(err.value)

    def test_a_recipe_holds_json_values_only(self):
        with pytest.raises(TypeError, match="Recipe.kwargs of f must hold JSON values only"):
            Recipe("f", {"env": object()})

    @pytest.mark.parametrize(
        "change, message",
        [
            ({"trainer": TrainerConfig(skip_first_episode=True)}, "needs demonstrations"),
            ({"backend_kind": "process", "kind": "human"}, "a person teaches in this process"),
            ({"fleet": FleetSpec(robots=3)}, "the env recipe's num_envs must be 3, got 2"),
        ],
    )
    def test_the_parts_are_checked_together(self, tmp_path, change, message):
        from torchrl_upms.config import BackendConfig

        data = dict(vars(small_spec(tmp_path)))
        if "kind" in change:
            data["teacher"] = TeacherSpec(data["teacher"].script, kind="human")
            data["backend"] = BackendConfig(backend=change["backend_kind"])
        else:
            data.update(change)
        with pytest.raises(ValueError, match=message):
            RunSpec(**data)

    def test_a_config_json_before_the_spec_reads(self, tmp_path):
        """A format-1 file (no teacher, optimizer, explorer, demonstrations or fleet)."""
        data = small_spec(tmp_path).to_json()
        for node in ("teacher", "optimizer", "explorer", "demonstrations", "fleet"):
            del data[node]
        spec = RunSpec.from_json({**data, "format_version": 1})
        assert spec.teacher is None and spec.optimizer.name == "adagrad"
        assert spec.learner == small_spec(tmp_path).learner


class TestWrittenOnceReadBack:
    def test_one_writer_of_config_json(self):
        """config.json has one writer in the package: the trainer, when the run starts."""
        calls = []
        for path in PACKAGE.rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.Call) and ast.unparse(node.func) == "write_run_config":
                    calls.append(path.relative_to(PACKAGE).as_posix())
        assert calls == ["trainers/trainer.py"]

    def test_the_command_s_config_json_is_its_spec(self, tmp_path):
        out = tmp_path / "out"
        flags = ["--obs", "state", "--episodes", "1", "--horizon", "8", "--no-progress"]
        lane.main([*flags, "--out", str(out)])
        run_dir = out / "checkpoints" / "upms-seed0"
        saved = read_run_spec(run_dir)
        expected = lane.RECIPE.spec(
            lane.parse_args([*flags, "--out", str(tmp_path / "o")]), "upms", 0, out
        )
        assert saved.to_json() == expected.to_json()
        written = json.loads((run_dir / "config.json").read_text())
        assert written["flags"]["horizon"] == 8 and written["format_version"] == 2
        # the recorded evaluation, read back, reproduces the run's last one
        from torchrl_upms.data.learner_io import load_learner

        scores = score(load_learner(run_dir), saved.evaluation.to_json())
        last = list(csv.DictReader((run_dir / "metrics.csv").open()))[-1]
        assert scores["eval_mean_abs_dist"] == pytest.approx(float(last["eval_mean_abs_dist"]))

    def test_an_older_metrics_factory_name_scores_the_same(self):
        learner = make_state_learner(7).eval()
        evaluation = {
            "env": {
                "factory": "torchrl_upms.envs.make.make_env",
                "kwargs": {
                    "kind": "lane",
                    "map_name": "loop_empty",
                    "num_envs": 2,
                    "obs": "state",
                    "seed": 0,
                },
            },
            "horizon": 8,
            "seeds": [100_000],
        }
        new = {
            "factory": "torchrl_upms.envs.make.make_lane_metrics",
            "kwargs": {"map_name": "loop_empty"},
        }
        old = {**new, "factory": "torchrl_upms.cli.scoring.lane_metrics"}
        assert score(learner, {**evaluation, "metrics": old}) == score(
            learner, {**evaluation, "metrics": new}
        )


class TestResumeKeepsTheProtocol:
    def test_a_changed_protocol_field_is_named_and_nothing_written(self, tmp_path):
        built = build_trainer(small_spec(tmp_path))
        built.trainer.train()
        built.close()
        run = tmp_path / "run"
        before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
        changed = build_trainer(small_spec(tmp_path, epochs=2, episodes=3))
        with pytest.raises(RunMismatchError, match=r"trainer\.epochs: 1 -> 2"):
            changed.trainer.train(resume=True)
        changed.close()
        assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before

    def test_how_long_and_how_it_shows_may_change(self, tmp_path):
        built = build_trainer(small_spec(tmp_path))
        built.trainer.train()
        built.close()
        longer = build_trainer(small_spec(tmp_path, episodes=3, threads=None))
        rows = longer.trainer.train(resume=True)
        longer.close()
        assert [r["episode"] for r in rows] == [0, 1, 2]

    @pytest.mark.parametrize(
        "saved, new, expected",
        [
            (
                {"algorithm": {"name": "upms", "description": "a"}},
                {"algorithm": {"name": "upms", "description": "b"}},
                [],
            ),
            ({"backend": {"backend": "direct"}}, {"backend": {"backend": "process"}}, []),
            (
                {"teacher": {"kind": "script", "view": True}},
                {"teacher": {"kind": "human", "view": False}},
                ["teacher.kind: 'script' -> 'human'"],
            ),
            (
                {"demonstrations": None},
                {"demonstrations": {"path": "d"}},
                ["demonstrations: None -> 'd'"],
            ),
        ],
    )
    def test_protocol_differences(self, saved, new, expected):
        found = protocol_differences(saved, new)
        assert [line.replace("demonstrations.path", "demonstrations") for line in found] == (
            expected
        )


class TestTheBuilder:
    def test_a_recipe_s_run_is_its_spec_built(self, tmp_path):
        """The command's rows equal those of its spec built and trained in Python."""
        out = tmp_path / "cmd"
        pendulum.main([*PENDULUM, "--out", str(out)])
        by_command = (out / "metrics.csv").read_text()
        spec = spec_of(pendulum.RECIPE, [*PENDULUM, "--out", str(out)], tmp_path / "py")
        built = build_trainer(spec)
        python_rows = built.trainer.train()
        built.close()
        header = by_command.splitlines()[0].split(",")
        first = dict(zip(header, by_command.splitlines()[1].split(","), strict=True))
        assert int(first["interventions"]) == python_rows[0]["interventions"]
        assert float(first["loss"]) == pytest.approx(python_rows[0]["loss"], rel=1e-6)

    def test_a_spec_without_recipes_is_refused(self, tmp_path):
        with pytest.raises(ValueError, match="needs a spec with env, learner and teacher"):
            build_trainer(RunSpec(algorithm=AlgorithmSpec("upms")))

    def test_a_fleet_needs_its_teaching(self, tmp_path):
        data = dict(vars(small_spec(tmp_path)))
        data["fleet"] = FleetSpec(robots=2)
        with pytest.raises(ValueError, match="needs its teaching"):
            build_trainer(RunSpec(**data))


class TestTrainedInItsFolder:
    """``BuiltRun.train_in_folder``: a spec's run trained in its folder as the command trains it."""

    def test_a_folder_that_holds_a_run_is_kept_unless_resumed_or_replaced(self, tmp_path):
        spec = small_spec(tmp_path, episodes=1, horizon=8)
        first = build_trainer(spec).train_in_folder()
        run_dir = tmp_path / "run"
        before = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
        built = build_trainer(spec)
        with pytest.raises(RunExistsError, match="already holds a run"):
            built.train_in_folder()
        assert all(e.is_closed for e in built.made)  # closed, though refused
        assert {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()} == before
        again = build_trainer(spec).train_in_folder(replace=True)  # removed whole, trained anew
        assert [r["interventions"] for r in again] == [r["interventions"] for r in first]

    def test_a_spec_without_a_folder_is_refused(self, tmp_path):
        built = build_trainer(small_spec(tmp_path, checkpoint_dir=None))
        with pytest.raises(ValueError, match="checkpoint_dir"):
            built.train_in_folder()
        built.close()


class TestOverBuiltParts:
    def test_a_part_replaced_before_the_run(self, tmp_path):
        torch.manual_seed(0)
        env = make_env("lane", "udem1", num_envs=2, obs="state", seed=0)
        parts = make_parts(
            env,
            make_teacher("lane", "udem1"),
            make_state_learner(7),
            "dagger",
            episodes=1,
            horizon=8,
            epochs=1,
            progress=False,
            log_dir=str(tmp_path / "logs"),
        )
        assert isinstance(parts, TrainerParts) and parts.evaluation is None
        eval_env = make_env("lane", "udem1", num_envs=2, obs="state", seed=1)
        from torchrl_upms.collectors.evaluation import Evaluation

        parts.evaluation = Evaluation(eval_env, horizon=8, seed=5)
        parts.logger = make_logger("csv", str(tmp_path / "other"), "mine")
        trainer = InteractiveTrainer.from_parts(parts)
        rows = trainer.train()
        trainer.close()
        assert "eval_mean_abs_dist" in rows[0] or "eval_return" in rows[0]
        assert (tmp_path / "other").is_dir()

    def test_parts_of_the_wrong_kind_are_named(self):
        with pytest.raises(TypeError, match="parts must be a TrainerParts"):
            InteractiveTrainer.from_parts({"env": None})

    def test_the_front_and_the_parts_train_alike(self, tmp_path):
        def rows(front: bool):
            torch.manual_seed(0)
            env = make_env("lane", "udem1", num_envs=2, obs="state", seed=0)
            args = (env, make_teacher("lane", "udem1"), make_state_learner(7), "upms-ne")
            kw = dict(
                episodes=2,
                horizon=16,
                epochs=1,
                progress=False,
                log_dir=str(tmp_path / f"logs{front}"),
            )
            t = (
                InteractiveTrainer(*args, **kw)
                if front
                else InteractiveTrainer.from_parts(make_parts(*args, **kw))
            )
            out = t.train()
            t.close()
            return [(r["interventions"], r["loss"]) for r in out]

        assert rows(True) == rows(False)


class TestTheCommandChecksItsSpecs:
    class Probe(pendulum.Pendulum):
        """Pendulum whose evaluation horizon is a flag no type checks: only its spec does."""

        def add_flags(self, parser) -> None:
            super().add_flags(parser)
            parser.add_argument("--score-steps", type=int, default=8)

        def spec(self, args, algorithm, seed, out):
            spec = super().spec(args, algorithm, seed, out)
            evaluation = EvaluationSpec(spec.env, args.score_steps, [100_000])
            return RunSpec(**{**vars(spec), "evaluation": evaluation})

    @pytest.mark.parametrize("steps, ok", [("8", True), ("0", False)])
    def test_a_value_only_the_spec_refuses_exits_2_before_any_work(
        self, tmp_path, capsys, steps, ok
    ):
        from torchrl_upms.cli.training_recipe import parse_args

        out = tmp_path / "out"
        flags = ["--score-steps", steps, "--out", str(out), "--algorithm", "dagger,upms"]
        if ok:
            assert parse_args(self.Probe(), flags).score_steps == 8
            return
        with pytest.raises(SystemExit) as exit_:
            parse_args(self.Probe(), flags)
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "the run dagger-seed0: EvaluationSpec.horizon must be >= 1, got 0." in err
        assert not out.exists()


class TestABuildThatFails:
    def test_the_envs_it_made_are_closed(self, tmp_path):
        """A spec that fails after its envs were made (demonstrations that cannot be read)
        leaves none of them open."""
        from torchrl_upms.run_spec import DemonstrationsSpec
        from torchrl_upms.trainers.demonstration_checks import DemonstrationsError

        made = []

        def my_env(**kwargs):
            made.append(make_env(**kwargs))
            return made[-1]

        data = dict(vars(small_spec(tmp_path)))
        data["env"] = Recipe("tests.my_env", small_spec(tmp_path).env.kwargs)
        data["demonstrations"] = DemonstrationsSpec(str(tmp_path / "no-such-dataset"))
        with pytest.raises(DemonstrationsError, match="no-such-dataset"):
            build_trainer(RunSpec(**data), factories={"tests.my_env": my_env})
        assert len(made) == 1 and made[0].is_closed
