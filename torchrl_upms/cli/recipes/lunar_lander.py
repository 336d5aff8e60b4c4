"""Safe interactive imitation learning on gymnasium's LunarLander, discrete (4 actions) or
continuous, with gymnasium's own ``heuristic`` as the teacher (a teacher nobody here wrote).

The teacher attends where a crash is near (tilted, spinning, near the screen's edge, or
falling fast near the ground: :mod:`torchrl_upms.envs.lunar_lander`); a crash is a safety
violation, a landing a success. The learner is categorical on the discrete lander (logits, its
``U_L`` the MC-dropout samples' mutual information) and an MLP with MC dropout on the
continuous one. Prints, per algorithm, the expert queries, the crashes during training and the
learner's return per episode alone on 10 held-out seeds beside the heuristic's own.

    torchrl-upms train lunar-lander                        # UPMS, 10 x 1000 steps, discrete
    torchrl-upms train lunar-lander --continuous           # LunarLanderContinuous
    torchrl-upms train lunar-lander --algorithm supervised,hg-dagger,upms-ne --seed 1
    torchrl-upms train lunar-lander --index-actions        # Categorical indices, not one-hot
"""

from __future__ import annotations

from torchrl_upms.cli.recipes.gym_task import GymTask
from torchrl_upms.cli.training_recipe import entry_points

RECIPE = GymTask(
    name="lunar-lander",
    doc=__doc__ or "",
    env_factory="torchrl_upms.envs.lunar_lander.make_lunar_lander_env",
    teacher_factory="torchrl_upms.envs.lunar_lander.make_lunar_lander_teacher",
    defaults={"episodes": 10, "horizon": 1000, "eval_horizon": 1000, "batch_size": 64},
    env_flags=(
        ("--continuous", "continuous", {"action": "store_true", "help": "2 throttles in [-1, 1]"}),
        (
            "--index-actions",
            "categorical_action_encoding",
            {"action": "store_true", "help": "discrete actions as indices (default: one-hot)"},
        ),
    ),
)


make_parser, main = entry_points(RECIPE)

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
