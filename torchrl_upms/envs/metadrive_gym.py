"""The gymnasium side of :mod:`torchrl_upms.envs.metadrive`: a ``SafeMetaDriveEnv`` built at its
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

from typing import Any

import gymnasium as gym
import numpy as np

from torchrl_upms.checks import check_choice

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
        if self.simulator is not None:
            self.simulator.close()
            self.simulator = None
