"""Every run with a checkpoint_dir leaves config.json (when it starts) and its final
learner.pt (when train returns), from Python as from the recipes; load_learner gives the
trained net back, bit-equal on the evaluation starts."""

import json

import pytest
import torch

from torchrl_upms import keys
from torchrl_upms.collectors.evaluation import ActWith
from torchrl_upms.contracts import draw_start_poses
from torchrl_upms.data.learner_io import load_learner
from torchrl_upms.envs import make_env, make_teacher
from torchrl_upms.modules.models import make_state_learner
from torchrl_upms.trainers.trainer import InteractiveTrainer


def trainer(run_dir, algorithm="upms-ne", **kw):
    torch.manual_seed(0)
    env = make_env("lane", "udem1", num_envs=2, obs="state", seed=0)
    return InteractiveTrainer(
        env,
        make_teacher("lane", "udem1"),
        make_state_learner(7),
        algorithm,
        episodes=2,
        horizon=16,
        epochs=1,
        log_dir=str(run_dir.parent / "logs"),
        checkpoint_dir=str(run_dir),
        progress=False,
        **kw,
    )


class TestRunFiles:
    @pytest.mark.parametrize("algorithm", ["upms-ne", "hg-dagger"])
    def test_config_written_when_the_run_starts(self, tmp_path, algorithm):
        t = trainer(tmp_path / "run", algorithm, seed=3)
        assert not (tmp_path / "run").exists()  # made: nothing written before train()
        config = tmp_path / "run" / "config.json"
        seen = []  # config.json as episode 0's training phase finds it
        t.register_training_hook(lambda done, total: seen.append(json.loads(config.read_text())))
        t.train()
        t.close()
        settings = seen[0]
        assert settings["algorithm"]["name"] == algorithm
        assert settings["trainer"]["seed"] == 3 and settings["trainer"]["episodes"] == 2
        assert settings["backend"]["backend"] == "direct"
        assert {"torch", "torchrl", "tensordict", "python"} <= set(settings["versions"])
        assert settings["run_id"] == t.run_id and len(t.run_id) == 32

    def test_final_learner_bit_equal_on_the_eval_starts(self, tmp_path):
        t = trainer(tmp_path / "run")
        t.train()
        t.close()
        with pytest.raises(ValueError, match="has no learner recipe"):
            load_learner(tmp_path / "run")  # made in Python: no recipe to rebuild from
        loaded = load_learner(tmp_path / "run", learner=make_state_learner(7))
        assert not loaded.training
        trained = t.learner.eval()
        actions = []
        for net in (trained, loaded):  # the same starts, the same MC-dropout draws
            env = make_env("lane", "udem1", num_envs=4, obs="state", seed=0)
            env.set_start_poses(draw_start_poses(env, t.config.eval_seed))
            torch.manual_seed(7)
            rollout = env.rollout(16, ActWith(net, keys.LEARNER_ACTION), break_when_any_done=False)
            actions.append(rollout["learner", "action"])
        assert torch.equal(*actions)

    def test_missing_learner_file_is_named(self, tmp_path):
        trainer(tmp_path / "run").close()
        with pytest.raises(FileNotFoundError, match="No learner.pt in"):
            load_learner(tmp_path / "run", learner=make_state_learner(7))
