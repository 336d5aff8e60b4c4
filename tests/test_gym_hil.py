"""gym-hil's PandaPickCube as a TorchRL env, its scripted pick teacher, gym-hil's own takeover
and the library's keyboard on its 4-d action (the gym-hil extra; MUJOCO_GL=egl headless)."""

import functools
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

pytest.importorskip("gym_hil", reason="gym-hil (the gym-hil extra) is not installed")
pytestmark = [pytest.mark.gym_hil, pytest.mark.timeout(600)]

import gymnasium as gym  # noqa: E402
from gym_hil.wrappers.hil_wrappers import InputsControlWrapper  # noqa: E402
from gym_hil.wrappers.intervention_utils import InputController  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_upms import keys  # noqa: E402
from torchrl_upms.envs import gym_hil as hg  # noqa: E402
from torchrl_upms.envs.gym_hil import (  # noqa: E402
    TAKEOVER,
    TELEOP_ACTION,
    make_panda_pick_env,
    pick_episodes,
)
from torchrl_upms.envs.gym_hil_teacher import (  # noqa: E402
    ABOVE,
    CLOSE,
    DESCEND,
    LIFT,
    PickTeacher,
    make_panda_learner,
    pick_action,
    pick_gate_ratio,
    pick_plan,
)
from torchrl_upms.human import CommandMapping, HumanTeacher, InputState, ScriptedInput  # noqa: E402
from torchrl_upms.mixing import TakeoverPolicy  # noqa: E402
from torchrl_upms.modules.teachers import GatedTeacher  # noqa: E402
from torchrl_upms.trainers.trainer import InteractiveTrainer  # noqa: E402


@pytest.fixture(scope="module")
def env():
    env = make_panda_pick_env(seed=0)
    yield env
    env.close()


def drive(env, act, seed: int, steps: int = 100):
    env.set_seed(seed)
    return env.rollout(steps, lambda td: td.set(keys.ACTION, act(td)), break_when_any_done=True)


def constant(action):
    return lambda td: torch.tensor(action, dtype=torch.float32)


class TestPandaPickEnv:
    def test_specs_and_keys(self, env):
        check_env_specs(env)
        td = env.reset()
        assert td[keys.OBSERVATION].shape == (hg.OBS_DIM,)
        for key, dtype in [
            (keys.OUT_OF_BOUNDS, torch.bool),
            (keys.SUCCESS, torch.bool),
            (TAKEOVER, torch.bool),
            (keys.TEACHER_IN_CONTROL, torch.bool),
        ]:
            assert td[key].shape == (1,) and td[key].dtype == dtype, key
        assert td[TELEOP_ACTION].shape == (hg.ACTION_DIM,)
        low, high = env.action_spec.space.low, env.action_spec.space.high
        assert low.tolist() == [-1, -1, -1, 0] and high.tolist() == [1, 1, 1, 2]
        assert 0.0 <= float(td[keys.OBSERVATION][hg.GRIPPER]) <= 1.0

    @pytest.mark.parametrize("seed", [0, 3])
    def test_seeded_cubes_repeat_in_their_area(self, env, seed):
        drawn = []
        for _ in range(2):
            env.set_seed(seed)
            drawn.append(torch.stack([env.reset()[keys.OBSERVATION][hg.CUBE] for _ in range(3)]))
        assert torch.equal(drawn[0], drawn[1])
        assert not torch.equal(drawn[0][0], drawn[0][1])  # a new cube at every reset
        xy = drawn[0][:, :2]
        assert ((xy >= torch.tensor([0.3, -0.15])) & (xy <= torch.tensor([0.5, 0.15]))).all()

    def test_numpy_global_generator_is_left_alone(self, env):
        np.random.seed(5)
        expected = np.random.random()
        np.random.seed(5)
        env.set_seed(1)
        env.reset()
        assert np.random.random() == expected

    @pytest.mark.parametrize(
        "action, axis, bound",
        [([0.0, 0.0, -1.0, 1.0], 2, 0.0), ([1.0, 0.0, 0.0, 1.0], 0, 0.6)],
        ids=["into the table", "the far wall"],
    )
    def test_violation_is_a_command_out_of_the_workspace(self, env, action, axis, bound):
        rollout = drive(env, constant(action), seed=0, steps=30)
        tool = rollout[keys.OBSERVATION][:, hg.TOOL]
        flagged = rollout["next", keys.OUT_OF_BOUNDS].squeeze(-1)
        expected = torch.tensor([hg.tool_target_outside(t.numpy(), action) for t in tool])
        assert torch.equal(flagged, expected)
        assert flagged[-5:].all() and not flagged[0]  # it reaches the bound and presses on
        reached = rollout["next", keys.OBSERVATION][-1, hg.TOOL][axis]
        assert abs(float(reached) - bound) < 0.02  # gym-hil holds the tool at its bound

    @pytest.mark.parametrize(
        "cube, outside",
        [([0.4, 0.0], False), ([0.56, 0.0], True), ([0.4, -0.21], True), ([0.26, 0.19], False)],
    )
    def test_cube_area(self, cube, outside):
        assert hg.cube_outside(np.array(cube + [0.02])) is outside


class TestPickTeacher:
    @pytest.mark.parametrize("seed", [0, 11])
    def test_phases_in_order_reach_success(self, env, seed):
        rollout = drive(env, pick_action, seed=seed)
        phases = pick_plan(rollout[keys.OBSERVATION])[0].squeeze(-1).tolist()
        visited = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
        assert visited == [ABOVE, DESCEND, CLOSE, LIFT]
        step = rollout["next"]
        assert bool(step[keys.SUCCESS][-1]) and bool(step["terminated"][-1])
        assert float(step["reward"][-1]) == 1.0 and not step[keys.OUT_OF_BOUNDS].any()

    def test_success_rate(self, env):
        out = pick_episodes(pick_action, env, episodes=4, seed=100)
        assert out == {"success_rate": 1.0, "violations": 0.0, "steps": out["steps"]}
        assert out["steps"] < 40

    @staticmethod
    def batch(tool, cube, closure, learner):
        obs = torch.zeros(len(tool), hg.OBS_DIM)
        obs[:, hg.TOOL], obs[:, hg.CUBE] = torch.tensor(tool), torch.tensor(cube)
        obs[:, hg.GRIPPER] = torch.tensor(closure)
        return TensorDict(
            {keys.OBSERVATION: obs, keys.LEARNER_ACTION: torch.tensor(learner)}, [len(tool)]
        )

    @pytest.mark.parametrize(
        "tool, closure, learner, intervenes",
        [
            ([0.4, 0.0, 0.08], 0.0, [1.0, 0.0, -0.4, 0.0], False),  # the teacher's own
            ([0.4, 0.0, 0.08], 0.0, [-1.0, 0.0, 0.0, 0.0], True),  # away from the cube
            ([0.4, 0.0, 0.08], 0.0, [1.0, 0.0, 0.0, 2.0], True),  # closing above: wrong
            ([0.5, 0.0, 0.08], 0.0, [0.0, 0.0, -1.0, 1.0], False),  # descending, keeps open
            ([0.5, 0.0, 0.02], 0.0, [0.0, 0.0, 0.0, 1.0], True),  # at the cube, not closing
            ([0.5, 0.0, 0.02], 0.5, [0.0, 0.0, 0.0, 1.5], False),  # closing
            ([0.5, 0.0, 0.03], 1.0, [0.0, 0.0, 1.0, 1.0], False),  # lifting, holding
            ([0.5, 0.0, 0.03], 1.0, [0.0, 0.0, 1.0, 0.0], True),  # opening while lifting
        ],
    )
    def test_gate(self, tool, closure, learner, intervenes):
        td = self.batch([tool], [[0.5, 0.0, 0.02]], [closure], [learner])
        teacher = PickTeacher()
        assert bool(teacher.gate(td)) is intervenes
        u = float(teacher.uncertainty_step(td)[keys.TEACHER_UNCERTAINTY])
        assert u == (0.0 if intervenes else float("inf"))

    def test_ratio_is_zero_on_the_teachers_action_and_one_at_the_gate(self):
        td = self.batch([[0.4, 0.0, 0.08]], [[0.5, 0.0, 0.02]], [0.0], [[0.0, 0.0, 0.0, 0.0]])
        td[keys.LEARNER_ACTION] = pick_action(td)
        assert float(pick_gate_ratio(td)) == pytest.approx(0.0, abs=1e-5)
        td[keys.LEARNER_ACTION] = torch.tensor([[0.0, 0.0, 0.0, 1.1]])  # standing, gripper at 1.1
        assert float(pick_gate_ratio(td)) == pytest.approx(1.0, abs=1e-5)

    def test_bad_input(self):
        td = TensorDict({keys.OBSERVATION: torch.zeros(2, hg.OBS_DIM)}, [2])
        with pytest.raises(KeyError, match="run the learner first"):
            PickTeacher().uncertainty_step(td)
        td = TensorDict({keys.OBSERVATION: torch.zeros(2, 18)}, [2])
        with pytest.raises(ValueError, match="observation has 18 features.*reads 24"):
            pick_action(td)
        with pytest.raises(TypeError, match="sticky"):
            PickTeacher(sticky="yes")

    def test_policy_runs_the_learner_first(self):
        torch.manual_seed(0)
        teacher, learner = PickTeacher(), make_panda_learner(hidden=(16,), num_samples=2)
        obs = torch.zeros(6, hg.OBS_DIM)
        obs[:, hg.TOOL] = torch.tensor([0.4, 0.1, 0.08])
        obs[:, hg.CUBE] = torch.tensor([0.5, 0.0, 0.02])
        td = TakeoverPolicy(teacher, learner)(TensorDict({keys.OBSERVATION: obs}, [6]))
        gate = teacher.gate(td)
        assert torch.equal(td[keys.MIX_SOURCE] == keys.SOURCE_TEACHER, gate)
        rows = gate.squeeze(-1)
        assert torch.equal(td[keys.ACTION][rows], pick_action(td)[rows])


class ScriptedController(InputController):
    """gym-hil's controller interface, played from a list: the takeover flag on the updates
    in ``held``, with ``deltas`` and ``gripper`` ("open", "close" or "no-op") there."""

    def __init__(self, held, deltas=(0.0, 0.0, -1.0), gripper="no-op"):
        super().__init__()
        self.held, self.deltas, self.gripper, self.updates = set(held), deltas, gripper, 0

    def update(self):
        self.intervention_flag = self.updates in self.held
        self.updates += 1

    def get_deltas(self):
        return self.deltas if self.intervention_flag else (0.0, 0.0, 0.0)

    def gripper_command(self):
        return self.gripper if self.intervention_flag else "no-op"


class ScriptedInputs(InputsControlWrapper):
    """gym-hil's own input layer (its step replaces the action and reports it) with a
    scripted controller in place of pynput's keyboard or a pad."""

    def __init__(self, env, controller):
        gym.Wrapper.__init__(self, env)
        self.controller, self.auto_reset, self.use_gripper = controller, False, True
        self.input_threshold = 0.001


class SilentInputs(gym.Wrapper):
    """An input layer that reports nothing in its info (a gym-hil without those keys)."""


def never(td):
    return torch.zeros(*td.batch_size, 1, dtype=torch.bool)


def bystander() -> GatedTeacher:
    """A teacher that never steps in (only a person's takeover labels)."""
    return GatedTeacher(pick_action, never, sticky=False, in_keys=[keys.OBSERVATION])


class TestGymHilTakeover:
    def test_the_persons_steps_are_the_teachers(self):
        controller = ScriptedController(range(3, 7))
        env = make_panda_pick_env(functools.partial(ScriptedInputs, controller=controller))
        try:
            env.set_seed(0)
            policy = TakeoverPolicy(bystander(), make_panda_learner(hidden=(8,), num_samples=2))
            rollout = env.rollout(10, policy, break_when_any_done=True)
        finally:
            env.close()
        took = rollout["next", TAKEOVER].squeeze(-1)
        assert took.tolist() == [i in range(3, 7) for i in range(10)]
        assert torch.equal(rollout[keys.TEACHER_QUERIED].squeeze(-1), took)
        assert torch.equal(rollout[keys.MIX_SOURCE].squeeze(-1) == keys.SOURCE_TEACHER, took)
        teleop = torch.tensor([0.0, 0.0, -1.0, 1.0])
        assert (rollout[keys.ACTION][took] == teleop).all()
        assert (rollout[keys.TEACHER_ACTION][took] == teleop).all()
        assert (rollout[keys.TEACHER_UNCERTAINTY][took] == 0).all()
        assert rollout["next", keys.TEACHER_IN_CONTROL][took].all()
        # the other steps: the learner's own action, executed (clipped) and reported as such
        low, high = torch.tensor([-1.0, -1, -1, 0]), torch.tensor([1.0, 1, 1, 2])
        executed = torch.minimum(torch.maximum(rollout[keys.ACTION][~took], low), high)
        assert torch.equal(rollout["next", TELEOP_ACTION][~took], executed)

    def test_takeovers_are_counted_and_labelled_by_the_trainer(self, tmp_path):
        horizon = 12
        controller = ScriptedController(range(horizon + 3, horizon + 8))  # 5 of episode 1
        inputs = functools.partial(ScriptedInputs, controller=controller)
        trainer = InteractiveTrainer(
            functools.partial(make_panda_pick_env, inputs),
            bystander(),
            make_panda_learner(hidden=(8,), num_samples=2),
            "hg-dagger",
            episodes=2,
            horizon=horizon,
            epochs=1,
            seed=0,
            log_dir=tmp_path,
            progress=False,
        )
        try:
            rows = trainer.train()
        finally:
            trainer.close()
        assert rows[0]["interventions"] == horizon  # the teacher-only episode 0
        assert rows[1]["interventions"] == 5 and rows[1]["teacher_steps"] == 5
        assert rows[1]["dataset_size"] == horizon + 5

    def test_a_gym_hil_without_the_info_keys_names_the_fix(self):
        env = make_panda_pick_env(SilentInputs)
        try:
            env.reset()
            with pytest.raises(KeyError, match=r"is_intervention.*gym-hil==0\.1\.14"):
                env.rand_step()
        finally:
            env.close()

    @pytest.mark.parametrize(
        "kwargs, error, match",
        [
            (dict(inputs="joystick"), ValueError, "inputs='joystick' is not one of"),
            (dict(max_steps=0), ValueError, "max_steps must be >= 1"),
            (dict(seed=-1), ValueError, "seed must be >= 0"),
            (dict(random_cube=1), TypeError, "random_cube"),
        ],
    )
    def test_bad_arguments(self, kwargs, error, match):
        with pytest.raises(error, match=match):
            make_panda_pick_env(**kwargs)


class TestLibraryKeyboard:
    """The library's own human teacher on the 4-d action: headless, a scripted device."""

    def test_a_held_command_drives_and_only_it_labels(self, tmp_path):
        horizon = 10
        down_closing = (0.0, 0.0, -1.0, 1.0)  # S and C held: down, closing
        held = list(range(1 + horizon + 2, 1 + horizon + 6))  # the collector's first poll
        device = ScriptedInput.hold(held, command=down_closing, total=1 + 2 * horizon)
        teacher = HumanTeacher(device, CommandMapping.panda())
        trainer = InteractiveTrainer(
            make_panda_pick_env,
            teacher,
            make_panda_learner(hidden=(8,), num_samples=2),
            "hg-dagger",
            episodes=2,
            horizon=horizon,
            epochs=1,
            seed=0,
            log_dir=tmp_path,
            progress=False,
        )
        try:
            rows = trainer.train()
        finally:
            trainer.close()
        assert rows[0]["interventions"] == 0  # nobody held the takeover in episode 0
        assert rows[1]["interventions"] == len(held) == rows[1]["teacher_steps"]
        data = trainer.dataset.all()
        labels = data[data[keys.LABEL_SOURCE].reshape(-1) == 0][keys.LABEL]
        assert labels.shape == (len(held), 4)
        assert (labels == torch.tensor([0.0, 0.0, -1.0, 2.0])).all()

    def test_no_key_is_a_still_tool(self):
        teacher = HumanTeacher(ScriptedInput([InputState()]), CommandMapping.panda())
        td = TensorDict({}, [])
        teacher.uncertainty_step(td)
        assert teacher.action_step(td)[keys.TEACHER_ACTION].tolist() == [0.0, 0.0, 0.0, 1.0]


@pytest.mark.parametrize("algorithm", ["hg-dagger", "upms-ne"])
def test_interactive_run(algorithm, tmp_path):
    torch.manual_seed(0)
    trainer = InteractiveTrainer(
        make_panda_pick_env,
        PickTeacher(),
        make_panda_learner(hidden=(32,), num_samples=5),
        algorithm,
        episodes=2,
        horizon=30,
        epochs=1,
        seed=0,
        log_dir=tmp_path,
        progress=False,
    )
    try:
        rows = trainer.train()
    finally:
        trainer.close()
    assert len(rows) == 2 and all(r["frames"] == 30 for r in rows)
    assert rows[0]["teacher_steps"] == 30 and rows[0]["safety_violations"] == 0
    assert rows[1]["teacher_steps"] + rows[1]["learner_steps"] == 30
    assert all(r["safety_violations"] is not None for r in rows)


RUN = """
from torchrl_upms.envs.gym_hil import make_panda_pick_env
env = make_panda_pick_env(seed=0)
td = env.rand_step(env.reset())
print("stepped", td["next", "observation"].shape[-1])
env.close()
"""


def run_python(code: str, *, environ: dict, prefix: tuple = ()) -> subprocess.CompletedProcess:
    command = [*prefix, sys.executable, "-c", textwrap.dedent(code)]
    return subprocess.run(command, capture_output=True, text=True, timeout=300, env=environ)


class TestProcess:
    def test_runs_with_the_network_cut(self, network_cut):
        run = run_python(RUN, environ=dict(os.environ, MUJOCO_GL="egl"), prefix=network_cut)
        assert run.returncode == 0, run.stderr[-2000:]
        assert "stepped 24" in run.stdout

    def test_no_display_and_no_mujoco_gl_names_the_fix(self):
        environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
        run = run_python(RUN, environ=environ)
        assert run.returncode != 0
        assert "RuntimeError" in run.stderr and "MUJOCO_GL=egl" in run.stderr, run.stderr[-2000:]
