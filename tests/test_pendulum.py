"""Pendulum-v1 pieces: the batched env factory and the scripted, gated teacher."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from torchrl_upms import keys
from torchrl_upms.collectors.evaluation import evaluate
from torchrl_upms.envs.pendulum import (
    GATE_ANGLE,
    GATE_SPEED,
    make_pendulum_env,
    make_pendulum_teacher,
    pendulum_should_intervene,
    pendulum_teacher_action,
)
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.trainer import InteractiveTrainer


def teacher_rollout(num_envs: int, seed: int, steps: int = 200):
    env = make_pendulum_env(num_envs=num_envs)
    env.set_seed(seed)

    def act(td):
        td.set(keys.ACTION, pendulum_teacher_action(td))
        return td

    return env.rollout(steps, act, break_when_any_done=False)


def angle(observation: torch.Tensor) -> torch.Tensor:
    return torch.atan2(observation[..., 1], observation[..., 0])


class TestPendulumEnv:
    @pytest.mark.parametrize("num_envs", [1, 3])
    def test_specs_and_batch(self, num_envs):
        env = make_pendulum_env(num_envs=num_envs)
        check_env_specs(env)
        expected = () if num_envs == 1 else (num_envs,)
        assert tuple(env.batch_size) == expected
        assert keys.TEACHER_IN_CONTROL in env.reset().keys(True, True)

    def test_bad_num_envs(self):
        with pytest.raises(ValueError, match="num_envs must be >= 1"):
            make_pendulum_env(num_envs=0)

    def test_seeded_resets_repeat(self):
        a, b = make_pendulum_env(num_envs=2), make_pendulum_env(num_envs=2)
        a.set_seed(7)
        b.set_seed(7)
        torch.testing.assert_close(a.reset()[keys.OBSERVATION], b.reset()[keys.OBSERVATION])


class TestPendulumTeacher:
    @pytest.mark.parametrize("seed", [0, 100])
    def test_swings_up_and_holds_the_top(self, seed):
        rollout = teacher_rollout(num_envs=8, seed=seed)
        theta = angle(rollout["next", keys.OBSERVATION])
        # From every random start: upright within 1 degree over the last 50 of 200 steps.
        assert theta[:, -50:].abs().max() < 0.02

    def test_gate(self):
        obs = torch.tensor(
            [
                [1.0, 0.0, 0.0],  # upright, still: absent
                [1.0, 0.0, GATE_SPEED + 0.1],  # upright, fast: attends
                [-1.0, 0.0, 0.0],  # hanging: attends
                [torch.cos(torch.tensor(GATE_ANGLE - 0.05)), 0.0, 0.0],
            ]
        )
        obs[3, 1] = torch.sin(torch.tensor(GATE_ANGLE - 0.05))
        td = TensorDict({keys.OBSERVATION: obs}, [4])
        assert pendulum_should_intervene(td).squeeze(-1).tolist() == [False, True, True, False]
        teacher = make_pendulum_teacher()
        u = teacher.uncertainty_step(td.clone())[keys.TEACHER_UNCERTAINTY].squeeze(-1)
        assert u.tolist() == [float("inf"), 0.0, 0.0, float("inf")]

    def test_scores_itself_through_evaluate(self):
        env = make_pendulum_env(num_envs=4)
        scores = [
            evaluate(
                make_pendulum_teacher(), env, horizon=200, seed=5, action_key=keys.TEACHER_ACTION
            )["eval_return"]
            for _ in range(2)
        ]
        assert scores[0] == scores[1]  # fixed seeds, the same starts
        assert scores[0] > -400  # random torques score about -1200 on Pendulum-v1


class TestPendulumTraining:
    def run(self, seed: int, tmp_path) -> list[dict]:
        torch.manual_seed(123)  # the learner's init: the same for every run here
        trainer = InteractiveTrainer(
            make_pendulum_env,  # a factory: the trainer makes the env and seeds it
            make_pendulum_teacher(sticky=True),
            make_state_learner(3, action_dim=1, hidden=(32,)),
            "upms-ne",
            episodes=2,
            horizon=30,
            epochs=1,
            seed=seed,
            log_dir=tmp_path,
            progress=False,
        )
        try:
            return trainer.train()
        finally:
            trainer.close()

    def test_same_seed_same_result(self, tmp_path):
        first, again, other = self.run(0, tmp_path), self.run(0, tmp_path), self.run(1, tmp_path)
        assert first == again
        assert [r["reward"] for r in first] != [r["reward"] for r in other]
        assert first[0]["safety_violations"] is None  # Pendulum has no out_of_bounds
