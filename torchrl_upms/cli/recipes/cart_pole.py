"""Safe interactive imitation learning on gymnasium's CartPole-v1 (2 actions) with a scripted
teacher that attends where the pole leans or the cart strays (:mod:`torchrl_upms.envs.cart_pole`).

A fall is a safety violation, 500 steps balanced a success. The learner is categorical (logits,
its ``U_L`` the MC-dropout samples' mutual information). Prints, per algorithm, the expert
queries, the falls during training and the learner's return alone on 10 held-out seeds.

    torchrl-upms train cart-pole                            # UPMS, 10 x 500 steps
    torchrl-upms train cart-pole --algorithm supervised,upms-ne --episodes 5
"""

from __future__ import annotations

from torchrl_upms.cli.recipes.gym_task import GymTask
from torchrl_upms.cli.training_recipe import entry_points

RECIPE = GymTask(
    name="cart-pole",
    doc=__doc__ or "",
    env_factory="torchrl_upms.envs.cart_pole.make_cart_pole_env",
    teacher_factory="torchrl_upms.envs.cart_pole.make_cart_pole_teacher",
    defaults={"episodes": 10, "horizon": 500, "eval_horizon": 500, "batch_size": 64},
    env_flags=(
        (
            "--index-actions",
            "categorical_action_encoding",
            {"action": "store_true", "help": "actions as indices (default: one-hot)"},
        ),
    ),
)


make_parser, main = entry_points(RECIPE)

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
