"""Safe interactive imitation learning on gymnasium's CarRacing-v3, learner from pixels.

The recipe is :mod:`torchrl_upms.cli.recipes.car_racing` (also
``torchrl-upms train car-racing``, with the same flags).

    python examples/car_racing.py                             # UPMS, 10 episodes x 1000 steps
    python examples/car_racing.py --algorithm upms,dagger --episodes 5
    python examples/car_racing.py --teacher human            # drive it yourself
"""

from torchrl_upms.cli.recipes.car_racing import main

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
