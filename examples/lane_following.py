"""Safe interactive imitation learning for lane following (the UPMS paper's experiment).

The recipe is :mod:`torchrl_upms.cli.recipes.lane` (also ``torchrl-upms train lane``, with the
same flags): a privileged pure-pursuit teacher and a learner with MC dropout share control of
the robot; the chosen algorithm decides who acts, what is aggregated, and the learner trains
after every episode. Writes OUT/metrics.csv, OUT/fig3.png and every run's folder
OUT/checkpoints/<algorithm>-seed<seed>/.

    python examples/lane_following.py                         # UPMS, camera, udem1, 10 x 512
    python examples/lane_following.py --algorithm all --obs state --episodes 5
    python examples/lane_following.py --teacher human --input keyboard   # teach it yourself
"""

from torchrl_upms.cli.recipes.lane import main

if __name__ == "__main__":
    main()
