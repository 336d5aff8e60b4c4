"""Duckietown tile maps: parsing, lane geometry (Bezier curves, the route), the texture.

Examples:
    >>> from torchrl_upms.envs.lane.maps import load_map
    >>> load_map("loop_empty").grid_size
    (8, 7)
"""

from torchrl_upms.envs.lane.maps.tile_map import BUILTIN_MAPS, LanePose, TileMap, load_map

__all__ = ["BUILTIN_MAPS", "LanePose", "TileMap", "load_map"]
