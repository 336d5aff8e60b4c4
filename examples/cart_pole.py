"""Safe interactive imitation learning on gymnasium's CartPole-v1 (2 actions, a categorical
learner) with a scripted teacher.

The recipe is :mod:`torchrl_upms.cli.recipes.cart_pole` (also ``torchrl-upms train
cart-pole``, with the same flags).

    python examples/cart_pole.py                            # UPMS, 10 x 500 steps
    python examples/cart_pole.py --algorithm supervised,upms-ne,upms-cal
"""

from torchrl_upms.cli.recipes.cart_pole import main

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
