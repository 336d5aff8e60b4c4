"""MetaDrive's ``SafeMetaDriveEnv`` as a TorchRL env, set up as the field's safe-driving protocol.

The protocol of HACO and PVP (the ``metadrive`` extra, ``metadrive-simulator==0.4.3``),
checked against their code (repository, file, lines); EGPO's is its own (below) and is not
run here:

* train (:data:`SPLITS` ``"train"``): 50 maps from scenario seed 100, traffic density 0.06,
  out-of-route ends the episode. HACO ``haco/utils/human_in_the_loop_env.py`` lines 51, 52, 54 and
  62 (``environment_num`` 50, ``start_seed`` 100, ``traffic_density`` 0.06,
  ``out_of_route_done``); PVP ``pvp/experiments/metadrive/human_in_the_loop_env.py`` lines
  15-18 (the same four). Out of road is HACO's and PVP's test (off the lane, on the sidewalk or
  off the route: HACO lines 109-113, PVP lines 89-94), see
  :func:`~torchrl_upms._utils.compat.metadrive_protocol_env_class`.
* test (``"test"``): 50 unseen maps from seed 1000, horizon 1500, the rest as in training.
  HACO ``haco/utils/config.py`` line 1 and PVP ``pvp/utils/train_eval_config.py`` line 1
  (``baseline_eval_config``: ``start_seed=1000, horizon=1500``).
* horizon 1500 in training too: HACO ``haco/utils/config.py`` line 2 and PVP
  ``pvp/utils/train_eval_config.py`` line 2 (``baseline_train_config``).
* ``SafeMetaDriveEnv``'s own defaults stay: crashes do not end the episode, cost 1 per crash or
  out-of-road step, accident probability 0.8.
* the sensors are those of MetaDrive's PPO expert (:data:`EXPERT_SENSORS`: 240 lidar lasers
  of 50 m with the 4 nearest vehicles, no noise, no side or lane-line lasers), so the
  observation is the expert's 275-d input (before its correction, see
  :mod:`~torchrl_upms.envs.metadrive_expert`). This expert is MetaDrive's; EGPO and PVP's
  simulated human use other networks: EGPO a PPO-Lag expert of its own
  (``egpo_utils/expert.npz``, loaded at ``egpo_utils/expert_guided_env.py`` lines 69 and 85),
  PVP an SB3 PPO checkpoint (``metadrive_pvp_20m_steps``,
  ``pvp/experiments/metadrive/egpo/fakehuman_env.py`` lines 18-55 and 79, at commit
  ``abd5a39``). Only EGPO's gate is shared (see :mod:`~torchrl_upms.envs.metadrive_expert`).
* the simulator's semantics are named arguments: ``static_traffic_object``
  (:data:`STATIC_TRAFFIC_OBJECT`, MetaDrive 0.4.3's default ``True``: objects do not move and
  every contact step costs 1; HACO pins MetaDrive 0.2.4 and EGPO 0.2.3, whose objects were
  pushable) and ``out_of_road`` (``"protocol"``, above, or EGPO's ``"route"``).

EGPO's protocol, not run here: 100 train maps from seed 100
(``egpo_utils/expert_guided_env.py`` lines 41-42), horizon 1000 (line 56), MetaDrive 0.2.3's
default traffic density (its ``traffic_density=0.1``, line 48, is commented out; 0.05 by the
review of 2026-12-24), out of road only off the route (lines 147-148), and test maps from seed
500, 50 of them, horizon 1000 (``egpo_utils/common.py`` lines 188-194).

Keys, on every reset and step (``[*B, 1]``; see :mod:`torchrl_upms.keys`): ``"observation"``
``[*B, 275]`` float in ``[0, 1]``; ``("safety", "cost")`` (MetaDrive's native cost),
``("safety", "crash_vehicle")``, ``("safety", "crash_object")``, ``("safety", "out_of_road")``,
``("safety", "success")`` (arrived), ``("safety", "route_completion")``; and
``"out_of_bounds"`` = native cost > 0, the safety violation the trainer counts
(:class:`~torchrl_upms.trainers.tally.EpisodeTally`). Actions ``[*B, 2]`` (steering,
throttle / brake) in ``[-1, 1]``, clipped before they reach the car.

Assets: MetaDrive's engine downloads its assets (models, textures) at the first ``reset()``
when they are missing. A run that renders nothing (the default: ``use_render`` and
``image_observation`` off) never reads them, so that download is skipped
(:func:`~torchrl_upms._utils.compat.metadrive_asset_pull_skipped`) and the env runs offline;
asking for a render without the assets raises a ``ValueError`` naming the command that
fetches them. MetaDrive allows one engine per process: an env of ``num_envs > 1`` runs its
simulators in worker processes (TorchRL's ``ParallelEnv``), and a second in-process env
(``num_envs=1``) needs the first one closed.
"""

from __future__ import annotations

import functools
import logging
from typing import Any

from torchrl.envs import GymWrapper, ParallelEnv, TransformedEnv

from torchrl_upms.checks import check_bool, check_choice, check_int, check_real
from torchrl_upms.envs.metadrive_gym import (  # noqa: F401 (OBS_DIM re-exported)
    OBS_DIM,
    OUT_OF_ROAD_RULES,
    MetaDriveSignals,
)
from torchrl_upms.modules.teachers import with_teacher_state

# split: (first scenario seed, number of maps, horizon); see the module docstring.
SPLITS = {"train": (100, 50, 1500), "test": (1000, 50, 1500)}
TRAFFIC_DENSITY = 0.06
# MetaDrive's static_traffic_object: 0.4.3's default (immovable traffic objects, a cost every
# contact step), which the stored runs used; MetaDrive 0.2.x's objects were pushable (False)
STATIC_TRAFFIC_OBJECT = True
# The PPO expert's own sensors (metadrive/examples/ppo_expert/torch_expert.py).
EXPERT_SENSORS = {
    "lidar": dict(num_lasers=240, distance=50, num_others=4, gaussian_noise=0.0, dropout_prob=0.0),
    "side_detector": dict(num_lasers=0, distance=50, gaussian_noise=0.0, dropout_prob=0.0),
    "lane_line_detector": dict(num_lasers=0, distance=20, gaussian_noise=0.0, dropout_prob=0.0),
}
RENDER_OPTIONS = ("use_render", "image_observation")
PULL_ASSETS = "python -m metadrive.pull_asset"


def metadrive_config(
    split: str = "train",
    *,
    num_maps: int | None = None,
    start_seed: int | None = None,
    horizon: int | None = None,
    traffic_density: float = TRAFFIC_DENSITY,
    static_traffic_object: bool = STATIC_TRAFFIC_OBJECT,
    **config: Any,
) -> dict:
    """The ``SafeMetaDriveEnv`` config of a split (see the module docstring), checked.

    ``num_maps``, ``start_seed`` and ``horizon`` default to the split's; a split's maps must
    not overlap the other split's (the test maps are unseen). ``config`` adds or overrides
    MetaDrive options (a ``vehicle_config`` is merged over :data:`EXPERT_SENSORS`).

    Args:
        split: ``"train"`` or ``"test"`` (:data:`SPLITS`).
        num_maps: the number of maps (default: the split's).
        start_seed: the first map's scenario seed (default: the split's).
        horizon: steps at most per episode (default: the split's).
        traffic_density: MetaDrive's ``traffic_density``.
        static_traffic_object: MetaDrive's ``static_traffic_object``, written into the config
            so the simulator's semantics are a named choice: ``True`` (MetaDrive 0.4.3's
            default, :data:`STATIC_TRAFFIC_OBJECT`, the stored runs') makes cones and
            warning triangles immovable, so a car against one accrues a cost every contact
            step; ``False`` makes them pushable, as in the MetaDrive 0.2.x that HACO (0.2.4)
            and EGPO (0.2.3) pin.
        **config: other MetaDrive options, added or overriding.

    Returns:
        The config ``SafeMetaDriveEnv`` is built with.

    Raises:
        TypeError: ``static_traffic_object`` not a bool.
        ValueError: an unknown split, ``num_maps < 1``, a negative ``start_seed``, maps that
            overlap the other split's, ``horizon < 1``, or a render (``use_render`` or
            ``image_observation``) without MetaDrive's assets installed.

    Examples:
        >>> cfg = metadrive_config("test")
        >>> cfg["start_seed"], cfg["num_scenarios"], cfg["horizon"], cfg["traffic_density"]
        (1000, 50, 1500, 0.06)
        >>> cfg["static_traffic_object"], metadrive_config(static_traffic_object=False)[
        ...     "static_traffic_object"]
        (True, False)
        >>> metadrive_config("train", start_seed=1020)
        Traceback (most recent call last):
        ...
        ValueError: start_seed=1020, num_maps=50: the train maps [1020, 1070) overlap the test maps [1000, 1050); ...
    """  # noqa: E501
    check_choice("split", split, tuple(SPLITS))
    first, count, steps = SPLITS[split]
    start_seed = first if start_seed is None else check_int("start_seed", start_seed, low=0)
    num_maps = count if num_maps is None else check_int("num_maps", num_maps, low=1)
    horizon = steps if horizon is None else check_int("horizon", horizon, low=1)
    check_real("traffic_density", traffic_density, low=0.0, high=1.0)
    check_bool("static_traffic_object", static_traffic_object)
    for other, (o_first, o_count, _) in SPLITS.items():
        if other != split and start_seed < o_first + o_count and o_first < start_seed + num_maps:
            raise ValueError(
                f"start_seed={start_seed}, num_maps={num_maps}: the {split} maps "
                f"[{start_seed}, {start_seed + num_maps}) overlap the {other} maps "
                f"[{o_first}, {o_first + o_count}); choose a start_seed outside them."
            )
    renders = [name for name in RENDER_OPTIONS if config.get(name)]
    if renders:
        from torchrl_upms._utils.compat import metadrive_assets_present

        if not metadrive_assets_present():
            raise ValueError(
                f"{renders[0]}=True renders, which needs MetaDrive's assets, and they are not "
                f"installed: run `{PULL_ASSETS}` once (it downloads them), or leave "
                f"{' and '.join(RENDER_OPTIONS)} off (state runs need no assets)."
            )
    vehicle = {name: dict(sensor) for name, sensor in EXPERT_SENSORS.items()}
    vehicle.update(config.pop("vehicle_config", {}))
    return dict(
        dict(
            use_render=False,
            image_observation=False,
            num_scenarios=num_maps,
            start_seed=start_seed,
            horizon=horizon,
            traffic_density=float(traffic_density),
            static_traffic_object=static_traffic_object,
            out_of_route_done=True,
            log_level=logging.WARNING,
            vehicle_config=vehicle,
        ),
        **config,
    )


def make_metadrive_gym_env(
    split: str = "train",
    *,
    render_mode: str | None = None,
    out_of_road: str = "protocol",
    **kwargs: Any,
) -> MetaDriveSignals:
    """One ``SafeMetaDriveEnv`` of ``split`` (gymnasium, this process) with the signals,
    built at its first reset.

    ``kwargs`` go to :func:`metadrive_config` (``static_traffic_object`` among them). The
    assets download is skipped unless the config renders in 3D; ``render_mode="rgb_array"``
    is MetaDrive's top-down view, which needs no assets; ``out_of_road`` is the out-of-road
    test, ``"protocol"`` (HACO's and PVP's, the default) or ``"route"`` (EGPO's: off the route
    only) (:class:`~torchrl_upms.envs.metadrive_gym.MetaDriveSignals`).
    """
    config = metadrive_config(split, **kwargs)
    renders = any(config.get(name) for name in RENDER_OPTIONS)
    return MetaDriveSignals(
        config, skip_asset_pull=not renders, render_mode=render_mode, out_of_road=out_of_road
    )


def _torchrl_env(split: str, kwargs: dict) -> GymWrapper:
    return GymWrapper(make_metadrive_gym_env(split, **kwargs))


def make_metadrive_env(
    split: str = "train",
    num_envs: int = 1,
    seed: int | None = None,
    **kwargs: Any,
) -> TransformedEnv:
    """``SafeMetaDriveEnv`` of ``split`` as a TorchRL env, with the teacher's state primer.

    ``num_envs == 1``: one env in this process (batch ``[]``); more: TorchRL's ``ParallelEnv``
    of ``num_envs`` worker processes (batch ``[num_envs]``), one simulator each. ``seed``
    seeds the scenario draws (worker ``i`` gets ``seed + i``); ``kwargs`` go to
    :func:`metadrive_config` (checked here, before any process starts; e.g.
    ``static_traffic_object``), but ``render_mode="rgb_array"`` (the top-down view, e.g. a
    person's live view) and ``out_of_road`` (``"protocol"`` or EGPO's ``"route"``) to the
    gymnasium env. A module-level
    factory: process and Ray collectors can make it (arguments through ``functools.partial``).

    Examples:
        >>> env = make_metadrive_env("train", seed=0)
        >>> td = env.reset()
        >>> td["observation"].shape, td["safety", "cost"].shape, td["out_of_bounds"].dtype
        (torch.Size([275]), torch.Size([1]), torch.bool)
        >>> env.rand_step(td)["next", "safety", "route_completion"].shape
        torch.Size([1])
        >>> env.close()
        >>> make_metadrive_env("val")
        Traceback (most recent call last):
        ...
        ValueError: split='val' is not one of ('train', 'test').
    """
    check_int("num_envs", num_envs, low=1)
    check_int("seed", seed, low=0, optional=True)
    gym_only = ("render_mode", "out_of_road")  # the gymnasium env's, not MetaDrive's
    metadrive_config(split, **{k: v for k, v in kwargs.items() if k not in gym_only})  # checks
    check_choice("out_of_road", kwargs.get("out_of_road", "protocol"), OUT_OF_ROAD_RULES)
    make = functools.partial(_torchrl_env, split, dict(kwargs))
    env = make() if num_envs == 1 else ParallelEnv(num_envs, make)
    if seed is not None:
        env.set_seed(seed)
    return with_teacher_state(env)
