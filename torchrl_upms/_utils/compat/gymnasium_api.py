"""gymnasium's undocumented ``CarRacing`` state: the track, the car's hull, the tiles visited
(written for gymnasium 1.x).

Examples:
    >>> import gymnasium as gym
    >>> car_racing_track(gym.make("Pendulum-v1"))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    AttributeError: PendulumEnv has no 'track' in gymnasium ...
"""

from __future__ import annotations

from typing import Any

from torchrl_upms._utils.compat.read import read


def car_racing_track(env: Any) -> list:
    """The track of a ``CarRacing`` env (under any gymnasium wrappers): its centre line, one
    ``(alpha, beta, x, y)`` per tile, as drawn at the last reset.

    Wraps ``CarRacing.track`` (gymnasium 1.x), the simulator's undocumented state. On an
    upgrade that renames it: read the new one.

    Examples:
        >>> import gymnasium as gym
        >>> car_racing_track(gym.make("Pendulum-v1"))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        AttributeError: PendulumEnv has no 'track' in gymnasium ...
    """
    return read(env.unwrapped, "track", "gymnasium", "car_racing_track")


def car_racing_hull(env: Any) -> Any:
    """The Box2D body of a ``CarRacing`` env's car (under any gymnasium wrappers): its
    ``position``, ``angle`` and ``linearVelocity``.

    Wraps ``CarRacing.car.hull`` (gymnasium 1.x), the simulator's undocumented state. On an
    upgrade that renames it: read the new one.

    Examples:
        >>> import gymnasium as gym
        >>> car_racing_hull(gym.make("Pendulum-v1"))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        AttributeError: PendulumEnv has no 'car' in gymnasium ...
    """
    car = read(env.unwrapped, "car", "gymnasium", "car_racing_hull")
    return read(car, "hull", "gymnasium", "car_racing_hull")


def car_racing_tiles_visited(env: Any) -> int:
    """How many track tiles a ``CarRacing`` env's car has visited since the last reset.

    Wraps ``CarRacing.tile_visited_count`` (gymnasium 1.x), the simulator's undocumented
    state. On an upgrade that renames it: read the new one.

    Examples:
        >>> import gymnasium as gym
        >>> car_racing_tiles_visited(gym.make("Pendulum-v1"))  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        AttributeError: PendulumEnv has no 'tile_visited_count' in gymnasium ...
    """
    return read(env.unwrapped, "tile_visited_count", "gymnasium", "car_racing_tiles_visited")
