"""The core's contracts and parts: protocols, no import circle, config, loss, evaluation,
checkpoints, batching, ensembles, loggers and devices, ending with trainer runs."""

import ast
import math
import os
import shutil
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.record.loggers import Logger

import torchrl_upms
from torchrl_upms import (
    BackendConfig,
    EnsembleUncertainty,
    GatedTeacher,
    InteractiveTrainer,
    RationalMixPolicy,
    TrainerConfig,
    evaluate,
    keys,
)
from torchrl_upms.contracts import LazyTeacher, TakeoverTeacher, find_start_pose_env
from torchrl_upms.envs import LaneFollowingEnv, PurePursuitTeacher, with_teacher_state
from torchrl_upms.envs.lane.signals import STATE_DIM
from torchrl_upms.mixing import TakeoverPolicy
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.losses import ImitationLoss

PACKAGE = Path(torchrl_upms.__file__).parent


def module_imports() -> dict[str, set[str]]:
    """Module-level ``torchrl_upms`` imports of every module of the package."""
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        deps = set()
        for node in ast.parse(path.read_text()).body:  # top level only: lazy imports are fine
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("torchrl_upms"):
                deps.update((node.module, f"{node.module}.{a.name}") for a in node.names)
        graph[name] = deps
    # "from package import submodule" depends on the submodule, else on the module named.
    return {
        name: {sub if sub in graph else mod for mod, sub in deps} - {name}
        for name, deps in graph.items()
    }


# The layers, bottom up (ARCHITECTURE.md): a module imports its own layer or those below.
LAYERS = {
    "_utils": 0,
    "keys": 1,
    "contracts": 1,
    "config": 1,
    "checks": 1,
    "run_spec": 1,
    "modules": 2,
    "mixing": 3,
    "fleet": 4,
    "collectors": 4,
    "record": 5,
    "trainers": 6,
    "data": 7,
    "cli": 8,
}
SIDE = {"envs", "human"}  # plug in from the side: the core never imports them


def layer_of(module: str):
    if module == "torchrl_upms":  # the package's face imports every layer: above them all
        return max(LAYERS.values()) + 1
    top = module.split(".")[1]
    return top if top in SIDE else LAYERS[top]


def all_imports() -> dict[str, set[str]]:
    """Every ``torchrl_upms`` import (lazy ones too) of every module but the package's face;
    ``from torchrl_upms import keys`` counts as ``torchrl_upms.keys``."""
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        name = name.removesuffix(".__init__")
        if name == "torchrl_upms":
            continue
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("torchrl_upms"):
                deps.update((node.module, f"{node.module}.{a.name}") for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(
                    (a.name, a.name) for a in node.names if a.name.startswith("torchrl_upms.")
                )
            elif imported_by_name(node):  # importlib.import_module("torchrl_upms...")
                deps.add((node.args[0].value, node.args[0].value))
        graph[name] = deps
    # "from package import submodule" depends on the submodule, else on the module named
    # ("from torchrl_upms import keys": torchrl_upms.keys).
    modules = set(graph) | {"torchrl_upms"}
    return {
        name: {sub if sub in modules else mod for mod, sub in deps} - {name}
        for name, deps in graph.items()
    }


def imported_by_name(node: ast.AST) -> bool:
    """``importlib.import_module("torchrl_upms...")`` with the name written out."""
    return (
        isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "import_module"
        and bool(node.args)
        and isinstance(node.args[0], ast.Constant)
        and str(node.args[0].value).startswith("torchrl_upms")
    )


def lane_trainer(tmp_path, algorithm="upms-ne-sl", learner=None, **kwargs):
    torch.manual_seed(0)
    env = with_teacher_state(LaneFollowingEnv(num_envs=2, obs="state", seed=0))
    settings = {"episodes": 2, "horizon": 32, "epochs": 1, "log_dir": str(tmp_path), **kwargs}
    return InteractiveTrainer(
        env,
        PurePursuitTeacher(env.base_env.map),
        learner or make_state_learner(STATE_DIM),
        algorithm,
        progress=False,
        **settings,
    )


class RecordingLogger(Logger):
    def __init__(self):
        super().__init__(exp_name="rec", log_dir="unused")
        self.scalars = []

    def _create_experiment(self):
        return None

    def log_scalar(self, name, value, step=None):
        self.scalars.append((name, value, step))

    def log_video(self, *args, **kwargs): ...
    def log_hparams(self, *args, **kwargs): ...
    def log_histogram(self, *args, **kwargs): ...
    def log_str(self, *args, **kwargs): ...


class TestContracts:
    def test_gated_teacher_meets_both_teacher_protocols(self):
        teacher = PurePursuitTeacher()
        assert isinstance(teacher, LazyTeacher) and isinstance(teacher, TakeoverTeacher)

    def test_start_pose_env_is_found_under_transforms(self):
        env = with_teacher_state(LaneFollowingEnv(num_envs=1, obs="state", seed=0))
        assert find_start_pose_env(env) is env.base_env

    @pytest.mark.parametrize("gate", [True, False])
    def test_takeover_asks_any_teacher_with_a_gate(self, gate):
        class Button(torch.nn.Module):  # not a GatedTeacher: only the gate() contract
            in_keys = ["observation"]
            out_keys = [keys.TEACHER_ACTION, keys.TEACHER_UNCERTAINTY]

            def gate(self, td):
                return torch.full((*td.batch_size, 1), gate)

            def forward(self, td):
                td.set(keys.TEACHER_ACTION, torch.ones(*td.batch_size, 2))
                return td.set(keys.TEACHER_UNCERTAINTY, torch.zeros(*td.batch_size, 1))

        policy = TakeoverPolicy(Button(), make_state_learner(3))
        policy.set_episode(1)
        td = policy(TensorDict({"observation": torch.randn(4, 3)}, [4]))
        assert (td[keys.MIX_SOURCE] == (0 if gate else 1)).all()


class TestImports:
    @pytest.mark.parametrize("lazy", [False, True], ids=["top-level", "with-lazy-imports"])
    def test_no_import_circle(self, lazy):
        # With lazy imports too: a lazy import that closes a circle only hides it.
        graph = all_imports() if lazy else module_imports()
        graph = {name: {d for d in deps if d in graph} for name, deps in graph.items()}
        state: dict[str, int] = {}

        def visit(name, path):
            state[name] = 1
            for dep in graph[name]:
                if state.get(dep) == 1:
                    pytest.fail(f"import circle: {' -> '.join([*path, dep])}")
                if dep not in state:
                    visit(dep, [*path, dep])
            state[name] = 2

        for name in graph:
            if name not in state:
                visit(name, [name])

    def test_imports_point_down(self):
        # Every import, lazy ones included, goes to the importer's layer or one below; the
        # side packages (envs, human) read the core up to the mixing rules, and only the
        # command line (the top) imports them.
        offenders = []
        for name, deps in all_imports().items():
            here = layer_of(name)
            for dep in deps:
                there = layer_of(dep)
                if here in SIDE:
                    ok = there in SIDE or there <= LAYERS["mixing"]
                elif there in SIDE:
                    ok = here == LAYERS["cli"]
                else:
                    ok = there <= here
                if not ok:
                    offenders.append(f"{name} -> {dep}")
        assert not offenders, offenders

    def test_every_package_has_a_layer(self):
        tops = {p.stem for p in PACKAGE.iterdir() if p.name != "__pycache__"}
        tops -= {"__init__", "py"}  # the face, and py.typed
        assert tops == set(LAYERS) | SIDE, tops ^ (set(LAYERS) | SIDE)

    def test_core_imports_no_env(self):
        # The core: all but the envs and the command line (its recipes build the envs).
        graph = module_imports()  # parsed once: the whole package's import graph
        names = [n for n in graph if n != "torchrl_upms"]
        core = [n for n in names if n.split(".")[1] not in ("envs", "cli")]
        assert core, "no core module found"
        for name in core:
            assert not any(".envs" in d for d in graph[name]), name


class TestConfig:
    @pytest.mark.parametrize(
        "kwargs,match",
        [
            ({"episodes": 0}, "episodes must be >= 1, got 0"),
            ({"horizon": -1}, "horizon must be >= 1"),
            ({"batch_size": 0}, "batch_size must be >= 1"),
            ({"epochs": -1}, "epochs must be >= 0"),
            ({"storage": "disk"}, "storage='disk'"),
        ],
    )
    def test_bad_values_are_named(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            TrainerConfig(**kwargs)

    def test_unknown_trainer_setting_is_named(self, tmp_path):
        with pytest.raises(TypeError, match="episodez"):
            lane_trainer(tmp_path, episodez=3)

    def test_epochs_zero_trains_nothing(self, tmp_path):
        trainer = lane_trainer(tmp_path, epochs=0)
        before = [p.clone() for p in trainer.learner.parameters()]
        rows = trainer.train()
        trainer.close()
        assert all(r["loss"] is None for r in rows)
        assert all(
            torch.equal(a, b) for a, b in zip(before, trainer.learner.parameters(), strict=True)
        )


class TestLossAndEvaluation:
    def test_ensemble_prediction_broadcasts_the_label(self):
        nets = [nn.Linear(3, 2) for _ in range(4)]
        learner = EnsembleUncertainty(nets)
        batch = TensorDict({"observation": torch.randn(5, 3), "label": torch.randn(5, 2)}, [5])
        loss = ImitationLoss(learner)(batch)["loss_imitation"]
        expected = torch.stack(
            [(n(batch["observation"]) - batch["label"]).pow(2).mean() for n in nets]
        ).mean()
        torch.testing.assert_close(loss, expected)

    def test_loss_keys_are_configurable(self):
        torch.manual_seed(0)
        learner = make_state_learner(3).eval()  # no dropout: the prediction is deterministic
        loss = ImitationLoss(learner)
        loss.set_keys(label="expert")
        assert "expert" in loss.in_keys and keys.LABEL not in loss.in_keys
        obs, expert = torch.randn(2, 3), torch.randn(2, 2)
        batch = TensorDict({"observation": obs, "expert": expert}, [2])  # no "label" key
        expected = (learner.predict(obs) - expert).pow(2).mean()
        torch.testing.assert_close(loss(batch)["loss_imitation"], expected)

    def test_horizon_zero_and_negative(self):
        env = LaneFollowingEnv(num_envs=1, obs="state", seed=0)
        out = evaluate(make_state_learner(STATE_DIM), env, horizon=0)
        assert out["eval_return"] is None and out["eval_out_of_bounds"] is None
        with pytest.raises(ValueError, match="horizon=-1"):
            evaluate(make_state_learner(STATE_DIM), env, horizon=-1)


class TestPolicyOptions:
    def test_validate_false_skips_the_checks(self):
        teacher = GatedTeacher(
            lambda td: td["observation"][..., :2], lambda td: td["x"] > 0, sticky=False
        )
        learner = make_state_learner(3)
        td = TensorDict({"observation": torch.randn(3, 3), "x": torch.ones(3, 1)}, [3])
        nan_learner = lambda td: learner(td).set(  # noqa: E731
            keys.LEARNER_UNCERTAINTY, torch.full((3, 1), math.nan)
        )
        wrapped = type("NanLearner", (torch.nn.Module,), {"forward": lambda s, t: nan_learner(t)})
        module = wrapped()
        module.in_keys, module.out_keys = ["observation"], learner.out_keys
        with pytest.raises(ValueError, match="NaN"):
            RationalMixPolicy(teacher, module, validate=True)(td.clone())
        out = RationalMixPolicy(teacher, module, validate=False)(td.clone())
        assert out[keys.MIX_SOURCE].shape == (3, 1)

    def test_primer_resets_true_to_false(self):
        env = with_teacher_state(LaneFollowingEnv(num_envs=2, obs="state", seed=0))
        td = env.reset()
        td.set("action", torch.zeros(2, 2))
        td.set(keys.next_key(keys.TEACHER_IN_CONTROL), torch.ones(2, 1, dtype=torch.bool))
        td = env.step(td)
        assert td["next", "teacher", "in_control"].all()
        assert not env.reset()[keys.TEACHER_IN_CONTROL].any()


class TestTrainerRuns:
    def test_episodes_split_across_batches_give_the_same_counts(self, tmp_path):
        one = lane_trainer(tmp_path / "a").train()
        split = lane_trainer(tmp_path / "b", backend=BackendConfig(max_frames_per_batch=16))
        assert split.num_envs == 2
        rows = split.train()
        steps = split._collector.steps_per_batch  # read before close() drops the collector
        split.close()
        assert steps == 8  # 2 envs x 8 steps = 16 frames: 4 batches per episode
        for a, b in zip(one, rows, strict=True):
            assert a["interventions"] == b["interventions"] and a["frames"] == b["frames"] == 64

    def test_ensemble_learner_with_ensemble_dagger(self, tmp_path):
        torch.manual_seed(0)
        nets = [
            nn.Sequential(nn.Linear(STATE_DIM, 32), nn.Tanh(), nn.Linear(32, 2)) for _ in range(3)
        ]
        trainer = lane_trainer(tmp_path, "ensemble-dagger", learner=EnsembleUncertainty(nets))
        rows = trainer.train()
        trainer.close()
        assert rows[0]["interventions"] == 64 and rows[1]["interventions"] == 64  # asks always
        assert math.isfinite(rows[1]["loss"]) and len(trainer.dataset) == 128

    def test_custom_logger_gets_every_episode(self, tmp_path):
        logger = RecordingLogger()
        trainer = lane_trainer(tmp_path, logger=logger, checkpoint_dir=str(tmp_path / "ck"))
        trainer.train()
        trainer.close()
        steps = {step for name, _, step in logger.scalars if name == "interventions"}
        assert steps == {0, 1}

    def test_resume_from_an_interrupted_swap(self, tmp_path):
        ckpt = tmp_path / "ck"
        trainer = lane_trainer(tmp_path, episodes=2, checkpoint_dir=str(ckpt))
        trainer.train()
        trainer.close()
        # A crash between the swap's two renames leaves checkpoint.old (the last complete one)
        # and a complete checkpoint.tmp (here: a copy of it), and no checkpoint.
        shutil.rmtree(ckpt / "checkpoint.old")
        os.replace(ckpt / "checkpoint", ckpt / "checkpoint.old")
        shutil.copytree(ckpt / "checkpoint.old", ckpt / "checkpoint.tmp")
        resumed = lane_trainer(tmp_path, episodes=3, checkpoint_dir=str(ckpt))
        rows = resumed.train(resume=True)
        resumed.close()
        assert [r["episode"] for r in rows] == [0, 1, 2]  # episodes 0-1 restored, not rerun

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
    def test_env_and_policy_on_cuda(self):
        env = with_teacher_state(LaneFollowingEnv(num_envs=2, obs="state", seed=0, device="cuda"))
        teacher = PurePursuitTeacher(env.base_env.map)
        policy = RationalMixPolicy(teacher, make_state_learner(STATE_DIM).to("cuda"))
        td = policy(env.reset())
        assert td[keys.ACTION].device.type == "cuda"
        assert td[keys.TEACHER_QUERIED].device.type == "cuda"
