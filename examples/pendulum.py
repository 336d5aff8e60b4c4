"""Safe interactive imitation learning on gymnasium's Pendulum-v1 (UPMS beyond lane following).

The recipe is :mod:`torchrl_upms.cli.recipes.pendulum` (also ``torchrl-upms train
pendulum``, with the same flags).

    python examples/pendulum.py                               # UPMS, 10 episodes x 200 steps
    python examples/pendulum.py --algorithm all --episodes 5
    python examples/pendulum.py --backend process --num-collectors 2
    python examples/pendulum.py --teacher human --num-envs 1 # swing it up yourself
"""

from torchrl_upms.cli.recipes.pendulum import main

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
