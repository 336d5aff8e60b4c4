"""Safe interactive imitation learning on gymnasium's LunarLander, discrete or continuous, with
gymnasium's own ``heuristic`` as the teacher (needs the box2d extra).

The recipe is :mod:`torchrl_upms.cli.recipes.lunar_lander` (also ``torchrl-upms train
lunar-lander``, with the same flags).

    python examples/lunar_lander.py                        # UPMS, 10 x 1000 steps, 4 actions
    python examples/lunar_lander.py --continuous           # the continuous lander
    python examples/lunar_lander.py --algorithm supervised,hg-dagger,upms-cal
"""

from torchrl_upms.cli.recipes.lunar_lander import main

if __name__ == "__main__":  # process workers re-import this file: run only as a script
    main()
