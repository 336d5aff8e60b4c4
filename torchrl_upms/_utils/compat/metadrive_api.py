"""MetaDrive's private or undocumented parts: its assets folder, the engine's asset download,
the env's out-of-road hook (written for metadrive 0.4.3). Needs the ``metadrive`` extra (the
functions import it when called)."""

from __future__ import annotations

import contextlib
import functools
import inspect
import os
from collections.abc import Iterator

from torchrl_upms._utils.compat.read import read


def metadrive_assets_present() -> bool:
    """Whether MetaDrive's assets folder (models, textures, fonts: what any render needs) is
    installed.

    Reads ``metadrive.engine.asset_loader.AssetLoader.asset_path`` (metadrive 0.4.3), the folder
    the engine loads them from; it is not in the wheel (``python -m metadrive.pull_asset``
    downloads it). On an upgrade that moves it: read the new attribute.

    Examples:
        >>> isinstance(metadrive_assets_present(), bool)
        True
    """
    from metadrive.engine import asset_loader

    loader = read(asset_loader, "AssetLoader", "metadrive-simulator", "metadrive_assets_present")
    path = read(loader, "asset_path", "metadrive-simulator", "metadrive_assets_present")
    return os.path.isdir(str(path))


@contextlib.contextmanager
def metadrive_asset_pull_skipped() -> Iterator[None]:
    """Within the block, a MetaDrive engine built in this process does not download its assets.

    ``BaseEngine.__init__`` (metadrive 0.4.3) first calls the static ``BaseEngine.try_pull_asset``,
    which downloads the assets archive from the internet when the assets folder is missing
    (and fails with a ``URLError`` offline). A run that renders nothing (``use_render=False``,
    no image observation) never reads them, so the call is replaced by a no-op for the
    duration of the block only (the engine is built at the env's first ``reset()``) and put
    back after, even on an error. On an upgrade that renames it: patch the new function.

    Examples:
        >>> from metadrive.engine.base_engine import BaseEngine
        >>> with metadrive_asset_pull_skipped():
        ...     skipped = BaseEngine.try_pull_asset.__name__
        >>> skipped, BaseEngine.try_pull_asset.__name__
        ('_no_asset_pull', 'try_pull_asset')
    """
    from metadrive.engine.base_engine import BaseEngine

    read(BaseEngine, "try_pull_asset", "metadrive-simulator", "metadrive_asset_pull_skipped")
    original = inspect.getattr_static(BaseEngine, "try_pull_asset")
    BaseEngine.try_pull_asset = staticmethod(_no_asset_pull)
    try:
        yield
    finally:
        BaseEngine.try_pull_asset = original


def _no_asset_pull() -> None:
    """What ``BaseEngine.try_pull_asset`` is within :func:`metadrive_asset_pull_skipped`."""


@functools.cache
def metadrive_protocol_env_class(route_only: bool = False) -> type:
    """``SafeMetaDriveEnv`` whose out-of-road test is the protocol's (HACO, PVP): off the lane,
    on the sidewalk, or (with ``out_of_route_done``) off the route.

    ``route_only=True``: EGPO's test instead, out of road only off the route
    (``egpo_utils/expert_guided_env.py`` lines 147-148, ``_is_out_of_road`` returns
    ``vehicle.out_of_route``).

    Overrides the env's private hook ``MetaDriveEnv._is_out_of_road`` (metadrive 0.4.3), which
    decides both the out-of-road cost and the episode's end; MetaDrive's own, with
    ``out_of_route_done``, leaves the sidewalk out. HACO (``haco/utils/human_in_the_loop_env.py``,
    lines 109-113) and PVP (``pvp/experiments/metadrive/human_in_the_loop_env.py``, lines 89-94)
    override it the same way. On an upgrade that renames the hook: override the new one.

    Examples:
        >>> [c.__name__ for c in metadrive_protocol_env_class().__mro__[:2]]
        ['ProtocolSafeMetaDriveEnv', 'SafeMetaDriveEnv']
    """
    from metadrive.envs import metadrive_env
    from metadrive.envs.safe_metadrive_env import SafeMetaDriveEnv

    hook = "_is_out_of_road"
    read(metadrive_env.MetaDriveEnv, hook, "metadrive-simulator", "metadrive_protocol_env_class")

    def is_out_of_road(self, vehicle) -> bool:
        out = (not vehicle.on_lane) or vehicle.crash_sidewalk
        return bool(out or (self.config["out_of_route_done"] and vehicle.out_of_route))

    def is_off_route(self, vehicle) -> bool:
        return bool(vehicle.out_of_route)

    name = "RouteOnlySafeMetaDriveEnv" if route_only else "ProtocolSafeMetaDriveEnv"
    test = is_off_route if route_only else is_out_of_road
    return type(name, (SafeMetaDriveEnv,), {hook: test})
