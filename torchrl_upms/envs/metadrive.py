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

The gymnasium side of :mod:`torchrl_upms.envs.metadrive`: a ``SafeMetaDriveEnv`` built at its
first reset, whose observation carries the step's safety signals.

Examples:
    >>> from torchrl_upms.envs.metadrive import metadrive_config
    >>> env = MetaDriveSignals(metadrive_config("train"))
    >>> env.simulator is None  # no MetaDrive yet: specs can be read anywhere
    True
    >>> obs, _ = env.reset(seed=0)
    >>> obs["observation"].shape, obs["safety"]["cost"], 100 <= env.scenario < 150
    ((275,), array([0.], dtype=float32), True)
    >>> _ = env.reset(options={"scenario": 149})  # one map by its seed
    >>> env.scenario
    149
    >>> env.close()
"""

from __future__ import annotations

import functools
import logging
from typing import Any

import gymnasium as gym
import numpy as np
from torchrl.envs import GymWrapper, ParallelEnv, TransformedEnv

from torchrl_upms.checks import check_bool, check_choice, check_int, check_real
from torchrl_upms.modules.teachers import with_teacher_state

# the out-of-road test: "protocol" (HACO's and PVP's: off the lane, the sidewalk or the route),
# "route" (EGPO's: off the route only); see MetaDriveSignals
OUT_OF_ROAD_RULES = ("protocol", "route")
OBS_DIM = 275  # 19 ego state + 16 of the 4 nearest vehicles + 240 lidar
# info key of MetaDrive's step: the library's key under "safety" (see torchrl_upms.keys)
SIGNALS = {
    "cost": "cost",
    "crash_vehicle": "crash_vehicle",
    "crash_object": "crash_object",
    "out_of_road": "out_of_road",
    "arrive_dest": "success",
    "route_completion": "route_completion",
}
FLOAT_SIGNALS = ("cost", "route_completion")
FRAME_RATE = 10  # MetaDrive's defaults: 5 physics steps of 0.02 s per env step
TOPDOWN = dict(screen_size=(400, 400), film_size=(2000, 2000))  # a frame of 400 x 400, 200 m wide


def _signal_space() -> gym.spaces.Dict:
    spaces: dict[str, gym.spaces.Space] = {}
    for name in SIGNALS.values():
        if name == "route_completion":  # below 0 behind the start line
            spaces[name] = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        elif name in FLOAT_SIGNALS:
            spaces[name] = gym.spaces.Box(0.0, np.inf, (1,), np.float32)
        else:
            spaces[name] = gym.spaces.Box(0, 1, (1,), np.bool_)
    return gym.spaces.Dict(spaces)


class MetaDriveSignals(gym.Env):
    """A ``SafeMetaDriveEnv`` whose observation carries the step's safety signals, built at its
    first ``reset()``, with resets that draw the scenario from a generator of its own.

    Built late, so that TorchRL's ``ParallelEnv`` can read the specs in the parent process
    without a MetaDrive there (one engine a process: the parent may hold its own). MetaDrive's
    ``reset(seed=)`` picks the scenario (a seed in ``[start_seed, start_seed +
    num_scenarios)``) and draws it unseeded otherwise; here ``reset(seed=s)`` seeds the draw
    instead, so every later reset is repeatable, and ``reset(options={"scenario": s})`` drives
    map ``s`` (the test maps one by one, without touching the draw).

    ``render_mode="rgb_array"``: :meth:`render` gives MetaDrive's own top-down view
    (``[400, 400, 3]`` uint8, the car and its neighbours on the map), which needs no assets.

    Args:
        config: the ``SafeMetaDriveEnv`` config
            (:func:`~torchrl_upms.envs.metadrive.metadrive_config`: its sensors make the
            observation ``[275]``).
        skip_asset_pull: build the engine without downloading assets (see the module
            docstring); for configs that render nothing.
        out_of_road: the out-of-road test (``"protocol"``: HACO's and PVP's, off the lane,
            the sidewalk or the route; ``"route"``: EGPO's, off the route only), see
            :func:`~torchrl_upms._utils.compat.metadrive_protocol_env_class`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FRAME_RATE}

    def __init__(
        self,
        config: dict,
        *,
        skip_asset_pull: bool = True,
        render_mode: str | None = None,
        out_of_road: str = "protocol",
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r} is not one of (None, 'rgb_array').")
        self.out_of_road = check_choice("out_of_road", out_of_road, OUT_OF_ROAD_RULES)
        self.render_mode = render_mode
        self.config = dict(config)
        self.skip_asset_pull = bool(skip_asset_pull)
        self.observation_space: gym.spaces.Dict = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-0.0, 1.0, (OBS_DIM,), np.float32),
                "safety": _signal_space(),
                "out_of_bounds": gym.spaces.Box(0, 1, (1,), np.bool_),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.start_seed, self.num_maps = int(config["start_seed"]), int(config["num_scenarios"])
        self._rng = np.random.default_rng()
        self.scenario: int | None = None
        self.simulator: gym.Env | None = None  # the SafeMetaDriveEnv, from the first reset

    def _build(self) -> gym.Env:
        from torchrl_upms._utils.compat import metadrive_protocol_env_class

        route_only = self.out_of_road == "route"
        simulator = metadrive_protocol_env_class(route_only)(self.config)
        declared = {"observation": self.observation_space["observation"]}
        declared["action"] = self.action_space
        built = {"observation": simulator.observation_space, "action": simulator.action_space}
        for name, mine in declared.items():
            space = built[name]
            if space.shape != mine.shape:
                simulator.close()
                raise ValueError(
                    f"MetaDrive's {name} space is {space}, not {mine}: the config changes it "
                    "(leave the sensors and the action options as metadrive_config sets them)."
                )
        return simulator

    def _signals(self, obs: np.ndarray, info: dict) -> dict:
        safety = {}
        for info_key, name in SIGNALS.items():
            value = info.get(info_key, 0.0)
            dtype = np.float32 if name in FLOAT_SIGNALS else np.bool_
            safety[name] = np.array([value], dtype)
        return {
            "observation": np.asarray(obs, np.float32),
            "safety": safety,
            "out_of_bounds": np.array([float(info.get("cost", 0.0)) > 0.0], np.bool_),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts an episode on ``options["scenario"]`` (one of this env's maps) or on a map
        drawn by the env's generator (reseeded with ``seed``); the observation with its signals,
        and MetaDrive's info without a cost (no step yet)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        chosen = (options or {}).get("scenario")
        last = self.start_seed + self.num_maps
        if chosen is not None and not self.start_seed <= int(chosen) < last:
            raise ValueError(
                f"options['scenario']={chosen!r} is not one of this env's maps "
                f"[{self.start_seed}, {last})."
            )
        if self.simulator is None:
            self.simulator = self._build()
        if chosen is None:
            self.scenario = self.start_seed + int(self._rng.integers(self.num_maps))
        else:
            self.scenario = int(chosen)
        if self.skip_asset_pull:
            from torchrl_upms._utils.compat import metadrive_asset_pull_skipped

            with metadrive_asset_pull_skipped():
                obs, info = self.simulator.reset(seed=self.scenario)
        else:
            obs, info = self.simulator.reset(seed=self.scenario)
        info = {k: v for k, v in info.items() if k != "cost"}  # no step yet: no cost
        return self._signals(obs, info), info

    def step(self, action):
        """One MetaDrive step of ``action`` (clipped to ``[-1, 1]``): the observation with the
        step's signals, the reward, terminated, truncated and MetaDrive's info."""
        if self.simulator is None:
            raise RuntimeError("MetaDriveSignals.step() before the first reset().")
        action = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        obs, reward, terminated, truncated, info = self.simulator.step(action)
        return self._signals(obs, info), reward, terminated, truncated, info

    def render(self):
        """MetaDrive's top-down view of the map around the car, ``[400, 400, 3]`` uint8."""
        if self.render_mode != "rgb_array":
            raise ValueError(
                f"render() with render_mode={self.render_mode!r}: make the env with "
                "render_mode='rgb_array' for the top-down view."
            )
        if self.simulator is None:
            raise RuntimeError("MetaDriveSignals.render() before the first reset().")
        simulator: Any = self.simulator  # MetaDrive's render takes its own arguments
        return simulator.render(mode="topdown", window=False, **TOPDOWN)

    def close(self) -> None:
        """Closes MetaDrive's engine, if one was built (one engine a process)."""
        if self.simulator is not None:
            self.simulator.close()
            self.simulator = None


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
    only) (:class:`~torchrl_upms.envs.metadrive.MetaDriveSignals`).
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
