"""The training recipes behind ``torchrl-upms train`` and ``examples/*.py``: one file each
(``lane``, ``pendulum``, ``car_racing``), each a ``main(argv)`` that reads top to bottom."""
