"""Bad input gets a clear error naming the value at fault, before work is done where it can."""

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from torchrl_upms import RationalMixPolicy, confidence, keys, rational_weights
from torchrl_upms.config import BackendConfig, TrainerConfig
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.mc_dropout import MCDropoutUncertainty
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.algorithms import make_algorithm, parse_algorithms
from torchrl_upms.trainers.trainer import InteractiveTrainer

NAN, INF = float("nan"), float("inf")


def eager(action_fn, u_fn, prefix):
    """A module writing ``(prefix, "action")`` and ``(prefix, "uncertainty")``."""
    return TensorDictModule(
        lambda o: (action_fn(o), u_fn(o)),
        in_keys=["observation"],
        out_keys=[(prefix, "action"), (prefix, "uncertainty")],
    )


def batch(n=3):
    return TensorDict({"observation": torch.randn(n, 2)}, [n])


class TestUncertaintyValues:
    @pytest.mark.parametrize(
        "u, match",
        [([NAN], "NaN"), ([-0.1], "negative"), ([-INF], "negative"), ([0.0, NAN], "NaN")],
    )
    def test_confidence(self, u, match):
        with pytest.raises(ValueError, match=match):
            confidence(torch.tensor(u))

    @pytest.mark.parametrize("which", ["u_teacher", "u_learner"])
    def test_rational_weights_names_the_side(self, which):
        good, bad = torch.zeros(2), torch.tensor([0.0, NAN])
        args = (bad, good) if which == "u_teacher" else (good, bad)
        with pytest.raises(ValueError, match=which):
            rational_weights(*args)

    @pytest.mark.parametrize("k", [0, -1.0, NAN, True, "30"])
    def test_k(self, k):
        with pytest.raises(ValueError, match="k must be"):
            confidence(torch.zeros(1), k=k)
        with pytest.raises(ValueError, match="k must be"):
            RationalMixPolicy(make_teacher(), make_state_learner(7), k=k)

    @pytest.mark.parametrize("eps", [NAN, -1e-3, 2.5, INF])
    def test_eps(self, eps):
        with pytest.raises(ValueError, match="eps must be"):
            rational_weights(torch.zeros(1), torch.zeros(1), eps=eps)
        with pytest.raises(ValueError, match="eps must be"):
            RationalMixPolicy(make_teacher(), make_state_learner(7), eps=eps)

    def test_k_inf_is_a_hard_gate(self):
        alpha = confidence(torch.tensor([0.0, 1e-12, 1.0, INF]), k=INF)
        assert alpha.tolist() == [1.0, 0.0, 0.0, 0.0]
        a_t, a_l, p_t, imp = rational_weights(
            torch.tensor([0.0, INF]), torch.tensor([1e-3, 0.0]), k=INF
        )
        assert p_t.tolist() == [1.0, 0.0] and not imp.any()  # an attending teacher keeps control

    def test_k_inf_policy_gives_the_attending_teacher_control(self):
        teacher = eager(lambda o: -o, lambda o: torch.zeros(*o.shape[:-1], 1), "teacher")
        learner = eager(lambda o: o, lambda o: torch.full((*o.shape[:-1], 1), 1e-4), "learner")
        td = RationalMixPolicy(teacher, learner, k=INF)(batch(64))
        assert torch.all(td[keys.MIX_SOURCE] == keys.SOURCE_TEACHER)
        assert not torch.isnan(td[keys.MIX_ALPHA_LEARNER]).any()


class TestActions:
    def test_nan_learner_action_is_not_executed(self):
        teacher = eager(lambda o: -o, lambda o: torch.full((*o.shape[:-1], 1), INF), "teacher")
        learner = eager(lambda o: o * NAN, lambda o: torch.zeros(*o.shape[:-1], 1), "learner")
        with pytest.raises(ValueError, match=r"\('learner', 'action'\)"):
            RationalMixPolicy(teacher, learner)(batch())

    def test_nan_teacher_action_is_not_executed(self):
        teacher = eager(lambda o: o * NAN, lambda o: torch.zeros(*o.shape[:-1], 1), "teacher")
        learner = eager(lambda o: o, lambda o: torch.full((*o.shape[:-1], 1), INF), "learner")
        with pytest.raises(ValueError, match=r"\('teacher', 'action'\)"):
            RationalMixPolicy(teacher, learner)(batch())

    def test_wrong_batch_from_a_module_names_it(self):
        teacher = eager(lambda o: -o, lambda o: torch.zeros(*o.shape[:-1], 1), "teacher")
        learner = eager(
            lambda o: torch.zeros(5, 2), lambda o: torch.zeros(*o.shape[:-1], 1), "learner"
        )
        with pytest.raises(ValueError, match=r"The learner \(TensorDictModule\).*batch \[3\]"):
            RationalMixPolicy(teacher, learner)(batch())

    @pytest.mark.parametrize("kind", ["lane"])
    def test_nan_action_into_the_env(self, kind):
        env = make_env(kind, "loop_empty", num_envs=2, obs="state", seed=0)
        td = env.reset().set("action", torch.tensor([[0.5, 0.0], [NAN, 0.1]]))
        with pytest.raises(ValueError, match=r"NaN for robots \[1\]"):
            env.step(td)

    def test_nan_pose_is_not_read_as_no_intervention(self):
        env = make_env("lane", "loop_empty", num_envs=2, obs="state", seed=0)
        td = env.reset()
        td.set(("robot", "pose"), torch.full((2, 3), NAN))
        with pytest.raises(ValueError, match=r"\('robot', 'pose'\) contains NaN"):
            make_teacher("lane", "loop_empty").uncertainty_step(td)


class TestArguments:
    def test_mc_dropout_needs_dropout(self):
        with pytest.raises(ValueError, match="needs dropout"):
            MCDropoutUncertainty(torch.nn.Linear(3, 2))
        with pytest.raises(ValueError, match="only p = 0"):
            MCDropoutUncertainty(torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.Dropout(0.0)))

    @pytest.mark.parametrize("camera", [False, True])
    def test_the_factories_allow_dropout_zero_on_purpose(self, camera):
        from torchrl_upms.modules.models import make_camera_learner

        learner = make_camera_learner(dropout=0.0) if camera else make_state_learner(7, dropout=0.0)
        assert learner.num_samples >= 1  # a deterministic learner (U_L = 0), asked for

    @pytest.mark.parametrize("spec", ["", ",", " , "])
    def test_no_algorithm(self, spec):
        with pytest.raises(ValueError, match="No algorithm"):
            parse_algorithms(spec)

    @pytest.mark.parametrize(
        "field, value",
        [("episodes", 0), ("horizon", -1), ("batch_size", 0), ("epochs", -1), ("eval_every", 0)],
    )
    def test_trainer_config_names_the_field(self, field, value):
        with pytest.raises(ValueError, match=f"TrainerConfig.{field} must be"):
            TrainerConfig(**{field: value})

    def test_num_collectors(self):
        with pytest.raises(ValueError, match="num_collectors must be >= 1"):
            BackendConfig(backend="process", num_collectors=0)

    def test_epochs_zero_collects_without_training(self, tmp_path):
        """epochs=0 is a setting (collect only), not an error."""
        env = make_env("lane", "loop_empty", num_envs=2, obs="state", seed=0)
        learner = make_state_learner(7)
        before = [p.clone() for p in learner.parameters()]
        trainer = InteractiveTrainer(
            env,
            make_teacher("lane", "loop_empty"),
            learner,
            "upms-ne",
            episodes=2,
            horizon=16,
            epochs=0,
            log_dir=str(tmp_path),
            progress=False,
        )
        rows = trainer.train()
        trainer.close()
        assert [r["loss"] for r in rows] == [None, None] and rows[1]["dataset_size"] > 0
        assert all(torch.equal(a, b) for a, b in zip(before, learner.parameters(), strict=True))

    def test_both_absent_is_impossible_and_uninformative(self):
        assert math.isclose(rational_weights(torch.tensor(INF), torch.tensor(INF))[2].item(), 0.5)


class TestCommandLine:
    @pytest.mark.parametrize(
        "example, flags, message",
        [
            ("lane_following.py", ["--algorithm", ""], "No algorithm in ''"),
            ("lane_following.py", ["--seeds", "0"], "--seeds: must be >= 1, got 0"),
            ("lane_following.py", ["--teacher", "human", "--num-envs", "2"], "one robot"),
            (
                "lane_following.py",
                ["--env", "duckietown", "--compile-signals"],
                "--compile-signals is an option of the built-in env",
            ),
            ("pendulum.py", ["--threads", "0"], "--threads: must be >= 1, got 0"),
            ("car_racing.py", ["--algorithm", "dagger2"], "Unknown algorithm 'dagger2'"),
        ],
    )
    def test_bad_flags_exit_2_before_any_work(
        self, tmp_path, monkeypatch, capsys, example, flags, message
    ):
        """The example run as a script in this process (test_cli's test_a_fresh_process_exits_2
        checks the exit status of a fresh one)."""
        import runpy
        import sys
        from pathlib import Path

        out = tmp_path / "out"
        out.mkdir()
        (out / "metrics.csv").write_text("kept\n")
        script = Path(__file__).resolve().parents[1] / "examples" / example
        monkeypatch.setattr(sys, "argv", [str(script), *flags, "--out", str(out)])
        with pytest.raises(SystemExit) as exit_:
            runpy.run_path(str(script), run_name="__main__")
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and message in err, err
        assert (out / "metrics.csv").read_text() == "kept\n"  # nothing was overwritten


class TestLoggers:
    @pytest.mark.parametrize("kind", ["csv", "tensorboard"])
    def test_every_episode_is_logged(self, tmp_path, kind):
        if kind == "tensorboard":
            pytest.importorskip("tensorboard")
        env = make_env("lane", "loop_empty", num_envs=1, obs="state", seed=0)
        config = TrainerConfig(
            episodes=2, horizon=8, epochs=1, log_dir=str(tmp_path), logger=kind, progress=False
        )
        teacher, learner = make_teacher("lane", "loop_empty"), make_state_learner(7)
        trainer = InteractiveTrainer(env, teacher, learner, "upms-ne", config)
        trainer.train()
        trainer.close()
        written = [p for p in tmp_path.rglob("*") if p.is_file()]
        if kind == "csv":
            scalars = next(p for p in written if p.name == "interventions.csv")
            assert len(scalars.read_text().splitlines()) == 2  # one line per episode
        else:
            assert any("tfevents" in p.name for p in written)

    def test_unknown_and_missing_loggers(self):
        import importlib.util

        from torchrl_upms.record.loggers import make_logger

        with pytest.raises(ValueError, match="TrainerConfig.logger='neptune'"):
            TrainerConfig(logger="neptune")
        missing = [k for k in ("wandb", "mlflow") if importlib.util.find_spec(k) is None]
        if not missing:
            pytest.skip("wandb and mlflow are both installed")
        with pytest.raises(ImportError, match=f"pip install {missing[0]}"):
            make_logger(missing[0], "runs", "x")


# --------------------------------------------------------------------------- constructors
def _constructors():
    """name -> a factory taking the keyword arguments under test (good defaults otherwise)."""
    from torch import nn
    from torchrl.data import Bounded

    from torchrl_upms.envs.car_racing import (
        ResizeFrames,
        make_car_racing_env,
        make_car_racing_teacher,
    )
    from torchrl_upms.envs.duckietown import DuckietownSimEnv, make_duckietown_env
    from torchrl_upms.envs.lane.camera import GroundCamera
    from torchrl_upms.envs.lane.env import LaneFollowingEnv
    from torchrl_upms.envs.lane.maps.tile_map import load_map
    from torchrl_upms.envs.lane.teacher import PurePursuitTeacher
    from torchrl_upms.envs.pendulum import make_pendulum_env, make_pendulum_teacher
    from torchrl_upms.human.flaws import HumanFlaws
    from torchrl_upms.human.pacing import RealTimePacing
    from torchrl_upms.human.simulated import SimulatedHuman
    from torchrl_upms.modules.ensemble import EnsembleUncertainty
    from torchrl_upms.modules.explorers import GaussianExplorer, UniformExplorer
    from torchrl_upms.modules.models import make_camera_learner
    from torchrl_upms.modules.teachers import GatedTeacher

    box = Bounded(-1.0, 1.0, shape=(2,))

    def net():
        return nn.Sequential(nn.Linear(3, 8), nn.Dropout(0.1), nn.Linear(8, 2))

    def gated(**kw):
        return GatedTeacher(**{"act": lambda td: td, "should_intervene": lambda td: td, **kw})

    return {
        "LaneFollowingEnv": lambda **kw: LaneFollowingEnv("loop_empty", obs="state", **kw),
        "GroundCamera": lambda **kw: GroundCamera(
            **{"tile_map": load_map("loop_empty"), "size": (60, 80), **kw}
        ),
        "make_pendulum_env": make_pendulum_env,
        "make_pendulum_teacher": make_pendulum_teacher,
        "make_car_racing_env": make_car_racing_env,
        "ResizeFrames": lambda **kw: ResizeFrames(**{"size": (64, 64), **kw}),
        "make_car_racing_teacher": make_car_racing_teacher,
        "DuckietownSimEnv": DuckietownSimEnv,  # the checks run before the simulator starts
        "make_duckietown_env": make_duckietown_env,
        "PurePursuitTeacher": lambda **kw: PurePursuitTeacher("loop_empty", **kw),
        "GatedTeacher": gated,
        "UniformExplorer": lambda **kw: UniformExplorer(**{"action_spec": box, **kw}),
        "GaussianExplorer": lambda **kw: GaussianExplorer(**{"action_spec": box, **kw}),
        "MCDropoutUncertainty": lambda **kw: MCDropoutUncertainty(**{"module": net(), **kw}),
        "EnsembleUncertainty": lambda **kw: EnsembleUncertainty(**{"modules": [net()] * 2, **kw}),
        "make_state_learner": lambda **kw: make_state_learner(**{"obs_dim": 7, **kw}),
        "make_camera_learner": make_camera_learner,
        "SimulatedHuman": lambda **kw: SimulatedHuman(
            **{"teacher": gated(sticky=False), "action_dim": 2, **kw}
        ),
        "SimulatedHuman.from_flaws": lambda **kw: SimulatedHuman.from_flaws(
            **{"teacher": gated(), "flaws": HumanFlaws(), "frame_rate": 30.0, **kw}
            | ({"action_spec": box} if "action_spec" not in kw else {})
        ),
        "HumanFlaws": HumanFlaws,
        "RealTimePacing": lambda **kw: RealTimePacing(**{"frame_rate": 30.0, **kw}),
        "TrainerConfig": TrainerConfig,
        "BackendConfig": BackendConfig,
    }


CONSTRUCTORS = _constructors()
V, T = ValueError, TypeError
BAD = [  # (constructor, argument, bad value, error, the name the message holds)
    ("LaneFollowingEnv", "max_yaw_rate", -2.0, V, None),  # would mirror the steering
    ("LaneFollowingEnv", "max_yaw_rate", NAN, V, None),  # every step out of bounds
    ("LaneFollowingEnv", "max_yaw_rate", INF, V, None),
    ("LaneFollowingEnv", "max_yaw_rate", "2", T, None),
    ("LaneFollowingEnv", "max_speed", 0.0, V, None),
    ("LaneFollowingEnv", "max_speed", True, T, None),
    ("LaneFollowingEnv", "frame_rate", NAN, V, None),
    ("LaneFollowingEnv", "texture_resolution", -1.0, V, None),
    ("LaneFollowingEnv", "num_envs", True, T, None),
    ("LaneFollowingEnv", "num_envs", 2.0, T, None),
    ("LaneFollowingEnv", "seed", "abc", T, None),
    ("LaneFollowingEnv", "seed", 1.5, T, None),
    ("LaneFollowingEnv", "start_noise", (0.03, NAN), V, "start_noise[1]"),
    ("LaneFollowingEnv", "start_noise", (-0.03, 0.1), V, "start_noise[0]"),
    ("LaneFollowingEnv", "start_noise", 0.1, T, None),
    ("LaneFollowingEnv", "domain_rand", "yes", T, None),
    ("LaneFollowingEnv", "compile_signals", 1, T, None),
    ("GroundCamera", "texture_resolution", NAN, V, None),
    ("GroundCamera", "size", (4, 80), V, "camera_size[0]"),
    ("GroundCamera", "tile_map", "loop_empty", T, None),
    ("make_pendulum_env", "num_envs", 0, V, None),
    ("make_pendulum_env", "num_envs", True, T, None),
    ("make_pendulum_teacher", "sticky", "no", T, None),
    ("make_car_racing_env", "image_size", (0, 64), V, "image_size[0]"),
    ("make_car_racing_env", "max_episode_steps", -1, V, None),
    ("make_car_racing_env", "points_ahead", 2.5, T, None),
    ("ResizeFrames", "size", (64,), V, None),
    ("make_car_racing_teacher", "always", "x", T, None),
    ("DuckietownSimEnv", "frame_skip", 0, V, None),
    ("DuckietownSimEnv", "seed", "a", T, None),
    ("DuckietownSimEnv", "yaw_gain", -1.0, V, None),
    ("DuckietownSimEnv", "camera_size", (60, 4), V, "camera_size[1]"),
    ("make_duckietown_env", "num_envs", 0, V, None),
    ("PurePursuitTeacher", "speed", 1.5, V, None),
    ("PurePursuitTeacher", "lookahead", 0.0, V, None),
    ("PurePursuitTeacher", "threshold", NAN, V, None),
    ("PurePursuitTeacher", "max_yaw_rate", -1.0, V, None),
    ("PurePursuitTeacher", "sticky", "y", T, None),
    ("PurePursuitTeacher", "tile_map", 3, T, None),
    ("GatedTeacher", "act", 3, T, None),
    ("GatedTeacher", "should_intervene", None, T, None),
    ("GatedTeacher", "ratio", 1.0, T, None),
    ("GatedTeacher", "sticky", 1, T, None),
    ("GatedTeacher", "in_keys", "observation", T, None),
    ("UniformExplorer", "action_spec", "box", T, None),
    ("UniformExplorer", "action_ndim", 0, V, None),
    ("GaussianExplorer", "sigma", -0.1, V, None),
    ("GaussianExplorer", "sigma", NAN, V, None),
    ("GaussianExplorer", "sigma", INF, V, None),
    ("GaussianExplorer", "action_ndim", True, T, None),
    ("MCDropoutUncertainty", "num_samples", 0, V, None),
    ("MCDropoutUncertainty", "num_samples", 2.5, T, None),
    ("MCDropoutUncertainty", "num_samples", True, T, None),
    ("MCDropoutUncertainty", "chunk_elements", 0, V, None),
    ("MCDropoutUncertainty", "module", "net", T, None),
    ("MCDropoutUncertainty", "require_dropout", "yes", T, None),
    ("MCDropoutUncertainty", "reduction", "median", V, None),
    ("MCDropoutUncertainty", "prefix", 3, T, None),
    ("EnsembleUncertainty", "modules", [torch.nn.Linear(3, 2), "x"], T, "modules[1]"),
    ("EnsembleUncertainty", "reduction", "median", V, None),
    ("make_state_learner", "obs_dim", 0, V, None),
    ("make_state_learner", "obs_dim", "7", T, None),
    ("make_state_learner", "dropout", 1.0, V, None),
    ("make_state_learner", "dropout", NAN, V, None),
    ("make_state_learner", "num_samples", 0, V, None),
    ("make_state_learner", "hidden", (64, 0), V, "hidden[1]"),
    ("make_state_learner", "action_dim", True, T, None),
    ("make_camera_learner", "camera_size", (4, 80), V, "camera_size[0]"),
    ("make_camera_learner", "mc", "none", V, None),
    ("make_camera_learner", "dropout", -0.1, V, None),
    ("SimulatedHuman", "delay_steps", -1, V, None),
    ("SimulatedHuman", "delay_steps", 1.5, T, None),
    ("SimulatedHuman", "action_delay_steps", True, T, None),
    ("SimulatedHuman", "noise_std", INF, V, None),
    ("SimulatedHuman", "lapse_prob", NAN, V, None),
    ("SimulatedHuman", "action_spec", "box", T, None),
    ("SimulatedHuman", "seed", "s", T, None),
    ("SimulatedHuman.from_flaws", "frame_rate", 0.0, V, None),
    ("SimulatedHuman.from_flaws", "flaws", {"reaction_delay": 0.3}, T, None),
    ("HumanFlaws", "reaction_delay", NAN, V, None),
    ("HumanFlaws", "motor_delay", True, T, None),
    ("HumanFlaws", "lapse_duration", "1", T, None),
    ("RealTimePacing", "frame_rate", 0, V, None),
    ("RealTimePacing", "frame_rate", INF, V, None),
    ("RealTimePacing", "frame_rate", "30", T, None),
    ("TrainerConfig", "seed", "abc", T, None),
    ("TrainerConfig", "seed", 1.5, T, None),
    ("TrainerConfig", "start_pose_seed", None, T, None),
    ("TrainerConfig", "episodes", True, T, None),
    ("TrainerConfig", "eval_horizon", 0, V, None),
    ("TrainerConfig", "progress", "yes", T, None),
    ("TrainerConfig", "log_dir", 3, T, None),
    ("TrainerConfig", "checkpoint_dir", 3, T, None),
    ("BackendConfig", "num_collectors", True, T, None),
    ("BackendConfig", "max_frames_per_batch", 0, V, None),
    ("BackendConfig", "options", [], T, None),
]


class TestEveryConstructorChecksItsNumbers:
    @pytest.mark.parametrize(
        "constructor, argument, value, error, named",
        BAD,
        ids=[f"{c}-{a}={v!r}" for c, a, v, _, _ in BAD],
    )
    def test_bad_value_is_named(self, constructor, argument, value, error, named):
        with pytest.raises(error) as raised:
            CONSTRUCTORS[constructor](**{argument: value})
        assert (named or argument) in str(raised.value)

    def test_every_constructor_is_tested(self):
        assert {c for c, *_ in BAD} == set(CONSTRUCTORS)

    @pytest.mark.parametrize("value", [float(2 * math.pi), 3, 1e-3])
    def test_good_numbers_pass(self, value):
        env = CONSTRUCTORS["LaneFollowingEnv"](max_yaw_rate=value, num_envs=1, seed=0)
        assert env.max_yaw_rate == float(value)


class TestTrainerChecksBeforeAnyFolder:
    def trainer(self, tmp_path, **kwargs):
        args = {
            "env": make_env("lane", "loop_empty", num_envs=1, obs="state", seed=0),
            "teacher": make_teacher("lane", "loop_empty"),
            "learner": make_state_learner(7),
            "algorithm": "upms-ne",
            **kwargs,
        }
        folders = {"log_dir": str(tmp_path / "logs"), "checkpoint_dir": str(tmp_path / "ckpt")}
        return InteractiveTrainer(**args, **folders, progress=False)

    @pytest.mark.parametrize(
        "argument, value, error",
        [
            ("seed", "abc", TypeError),
            ("seed", 0.5, TypeError),
            ("episodes", NAN, TypeError),
            ("horizon", 0, ValueError),
            ("config", {"episodes": 2}, TypeError),
            ("backend", "direct", TypeError),
            ("algorithm", 3, TypeError),
            ("teacher", "script", TypeError),
            ("learner", None, TypeError),
            ("optimizer", "adam", TypeError),
            ("explorer", 3, TypeError),
            ("eval_env", "lane", TypeError),
            ("eval_metrics", 1.0, TypeError),
            ("env", "lane", TypeError),
        ],
    )
    def test_bad_argument_makes_no_folder(self, tmp_path, argument, value, error):
        with pytest.raises(error, match=argument):
            self.trainer(tmp_path, **{argument: value})
        assert list(tmp_path.iterdir()) == []

    @pytest.mark.parametrize(
        "algorithm, params, named",
        [
            ("upms-conformal", {"tau": -1.0}, "tau"),
            ("upms-conformal", {"audit": 2.0}, "audit"),
            ("dagger", {"p": 1.5}, "p"),
        ],
    )
    def test_a_bad_rule_parameter_makes_no_folder(self, tmp_path, algorithm, params, named):
        """The rule is built before the logger: a refused parameter leaves nothing behind."""
        with pytest.raises(ValueError, match=named):
            self.trainer(tmp_path, algorithm=make_algorithm(algorithm, **params))
        assert list(tmp_path.iterdir()) == []

    def test_a_good_trainer_makes_its_folders(self, tmp_path):
        """The check above can fail: a trainer that starts writes under tmp_path."""
        trainer = self.trainer(tmp_path, episodes=1, horizon=4, epochs=0)
        trainer.train()
        trainer.close()
        assert (tmp_path / "ckpt").is_dir()
