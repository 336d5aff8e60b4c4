"""Duckietown-style tile maps: drivable area, pose check, lane pose, route and texture.

A map is a grid of tiles (0.585 m), each a kind and an orientation, as in Duckietown's map YAML
files (see :mod:`torchrl_upms.envs.lane.maps.tiles`). Tile ``(i, j)`` (column ``i``, row ``j``; row
0 is the YAML's first row) spans ``[i, i+1) x [j, j+1)`` tiles in the world's ``(x, z)`` plane. A
heading ``a`` points along ``(cos a, -sin a)``; positive ``a`` turns left
(:mod:`torchrl_upms.envs.lane.maps.heading`).

The lane geometry follows the simulator's: the lane pose of a robot is measured against the
Bezier lane curve of its tile whose chord best aligns with its heading, at the point the
simulator's own bisection on ``t`` finds (:mod:`torchrl_upms.envs.lane.maps.bezier`), so the numbers
agree with the real simulator (see ``tests/test_maps.py`` against its ground truth). The
built-in maps are YAML files in ``maps_data/``; :mod:`torchrl_upms.envs.lane.maps.route` builds the
route.

Examples:
    >>> import torch
    >>> m = load_map("loop_empty")
    >>> bool(m.drivable(torch.tensor([[1.5 * m.tile_size, 2.5 * m.tile_size]]))[0])
    True
    >>> round(m.route_length / m.tile_size, 1)  # the loop, in tiles
    18.3
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import torch
import yaml

from torchrl_upms.envs.lane.maps.bezier import (
    bezier_closest_t_lut,
    bezier_lut,
    bezier_point,
    bezier_tangent,
)
from torchrl_upms.envs.lane.maps.heading import heading_vector, right_vector, tangent_right
from torchrl_upms.envs.lane.maps.route import FieldsByName, Route, RouteProjection
from torchrl_upms.envs.lane.maps.texture import render_texture
from torchrl_upms.envs.lane.maps.tiles import (
    CAMERA_FORWARD,
    CENTER_BACK,
    DRIVABLE_KINDS,
    KINDS,
    LANE_OFFSET,
    MAX_CURVES,
    ROBOT_LENGTH,
    ROBOT_WIDTH,
    TILE_SIZE,
    grid_curves,
    parse_tile,
    tile_index,
)

__all__ = [
    "BUILTIN_MAPS",
    "CAMERA_FORWARD",
    "KINDS",
    "LANE_OFFSET",
    "TILE_SIZE",
    "LanePose",
    "TileMap",
    "heading_vector",
    "load_map",
    "parse_map_yaml",
    "right_vector",
]

BUILTIN_MAPS = ("loop_empty", "udem1")  # the YAML files in maps_data/


@dataclass(frozen=True, eq=False)
class LanePose(FieldsByName):
    """The simulator's lane pose of ``N`` robots; off-lane rows hold zeros.

    Fields can also be read by name, ``pose["dist"]``.

    Attributes:
        in_lane: ``[N]`` bool: on a drivable tile.
        dist: ``[N]``: signed distance to the lane curve, > 0 right of it.
        dot_dir: ``[N]``: cosine between the heading and the curve's tangent.
        angle_rad: ``[N]``: signed angle from the tangent to the heading, > 0 to the right.
        point: ``[N, 2]``: the curve's point the simulator's search finds.
        tangent: ``[N, 2]``: the curve's unit tangent there.
    """

    in_lane: torch.Tensor
    dist: torch.Tensor
    dot_dir: torch.Tensor
    angle_rad: torch.Tensor
    point: torch.Tensor
    tangent: torch.Tensor


class TileMap:
    """A Duckietown-style map with its lane geometry, in metres.

    Args:
        tiles: rows of tile strings (``"straight/N"``, ``"floor"``, ...), top row first.
        tile_size: the tile edge in metres.
        name: a label.
        route_start: the tile ``(i, j)`` the route starts on; defaults to the first drivable
            tile in row-major order (udem1: the outer loop).

    Examples:
        >>> m = TileMap([["curve_left/W", "curve_left/N"], ["curve_left/S", "curve_left/E"]])
        >>> m.grid_size, m.lane_pose(torch.tensor([[0.5, 0.7]]), torch.tensor([0.0]))["in_lane"]
        ((2, 2), tensor([True]))
    """

    def __init__(
        self,
        tiles: list[list[str]],
        *,
        tile_size: float = TILE_SIZE,
        name: str = "custom",
        route_start: tuple[int, int] | None = None,
    ) -> None:
        if not tiles or len({len(r) for r in tiles}) != 1:
            raise ValueError("A map needs a non-empty grid whose rows all have the same length.")
        self.name = name
        self.tile_size = float(tile_size)
        self.height, self.width = len(tiles), len(tiles[0])
        self.tiles = [[parse_tile(t) for t in row] for row in tiles]
        self.kind_index = torch.tensor([[KINDS.index(k) for k, _ in row] for row in self.tiles])
        self.orientation = torch.tensor([[o for _, o in row] for row in self.tiles])
        self.drivable_tiles = self.kind_index < len(DRIVABLE_KINDS)
        if not bool(self.drivable_tiles.any()):
            raise ValueError(f"Map {name!r} has no drivable tile.")
        self.curves, self.curve_valid = grid_curves(self.tiles, self.tile_size)  # [H, W, C, ...]
        self.curve_lut = bezier_lut(self.curves)  # [H, W, C, LUT_SIZE, 2]
        self.route = Route.from_curves(
            self.curves, self.curve_valid, self.tile_size, route_start, name=name
        )

    @property
    def grid_size(self) -> tuple[int, int]:
        """``(width, height)`` in tiles."""
        return self.width, self.height

    @property
    def extent(self) -> tuple[float, float]:
        """``(x_max, z_max)`` in metres."""
        return self.width * self.tile_size, self.height * self.tile_size

    @property
    def route_length(self) -> float:
        """Length of the route (one lap), metres."""
        return self.route.length

    def tile_coords(self, xz: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(i, j, inside)``: tile indices (clamped into the grid) and whether inside it."""
        return tile_index(xz, self.tile_size, self.width, self.height)

    def drivable(self, xz: torch.Tensor) -> torch.Tensor:
        """Bool ``[N]``: the points ``xz`` ``[N, 2]`` lie on drivable tiles."""
        i, j, inside = self.tile_coords(xz)
        return inside & self.drivable_tiles.to(xz.device)[j, i]

    def robot_points(self, xz: torch.Tensor, angle: torch.Tensor, factor: float = 1.0):
        """The points the simulator's pose check tests: centre, both wheels, front ``[N,4,2]``."""
        fwd, right = heading_vector(angle).to(xz), right_vector(angle).to(xz)
        centre = xz - CENTER_BACK * fwd
        half_w, half_l = factor * ROBOT_WIDTH / 2, factor * ROBOT_LENGTH / 2
        return torch.stack(
            [centre, centre - half_w * right, centre + half_w * right, centre + half_l * fwd], -2
        )

    def valid_pose(self, xz: torch.Tensor, angle: torch.Tensor, factor: float = 1.0):
        """Bool ``[N]``: centre, wheels and front all on drivable tiles (no map objects)."""
        pts = self.robot_points(xz, angle, factor)
        return self.drivable(pts.reshape(-1, 2)).reshape(pts.shape[:-1]).all(-1)

    def lane_pose(self, xz: torch.Tensor, angle: torch.Tensor) -> LanePose:
        """The simulator's lane pose against the curve its heading selects.

        Args:
            xz: positions ``[N, 2]`` (metres).
            angle: headings ``[N]`` (radians).

        Returns:
            A :class:`LanePose` of ``[N]`` (``point``, ``tangent``: ``[N, 2]``) rows in
            ``xz``'s dtype.
        """
        dtype = xz.dtype
        angle = angle.to(dtype)
        i, j, inside = self.tile_coords(xz)
        in_lane = inside & self.drivable_tiles.to(xz.device)[j, i]
        cps = self._cached("curves", xz)[j, i]  # [N, C, 4, 2]
        valid = self.curve_valid.to(xz.device)[j, i]
        direction = heading_vector(angle)
        chords = cps[..., 3, :] - cps[..., 0, :]
        dots = (chords * direction.unsqueeze(-2)).sum(-1).masked_fill(~valid, -math.inf)
        best = dots.argmax(-1)
        cps = cps[torch.arange(len(best), device=xz.device), best]  # [N, 4, 2]
        curve = (j * self.width + i) * MAX_CURVES + best
        t = bezier_closest_t_lut(self._cached("curve_lut", xz).reshape(-1, 2), curve, xz)
        point, tangent = bezier_point(cps, t), bezier_tangent(cps, t)
        dot_dir = (direction * tangent).sum(-1).clamp(-1.0, 1.0)
        right = tangent_right(tangent)
        dist = ((xz - point) * right).sum(-1)
        angle_rad = torch.acos(dot_dir)
        angle_rad = torch.where((direction * right).sum(-1) < 0, -angle_rad, angle_rad)
        zero = torch.zeros_like(dist)
        return LanePose(
            in_lane=in_lane,
            dist=torch.where(in_lane, dist, zero).to(dtype),
            dot_dir=torch.where(in_lane, dot_dir, zero).to(dtype),
            angle_rad=torch.where(in_lane, angle_rad, zero).to(dtype),
            point=torch.where(in_lane.unsqueeze(-1), point, 0.0).to(dtype),
            tangent=torch.where(in_lane.unsqueeze(-1), tangent, 0.0).to(dtype),
        )

    def _cached(self, name: str, like: torch.Tensor) -> torch.Tensor:
        """The tensor attribute ``name`` in ``like``'s dtype and device (converted once)."""
        key = (name, like.dtype, like.device)
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            cache[key] = getattr(self, name).to(device=like.device, dtype=like.dtype)
        return cache[key]

    def route_projection(self, xz: torch.Tensor) -> RouteProjection:
        """Projects points ``[N, 2]`` onto the route (see :meth:`Route.project`)."""
        return self.route.project(xz)

    def route_point(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The route's point and unit tangent at arc length ``s`` (wrapped), ``[N, 2]`` each."""
        return self.route.point_at(s)

    def texture(self, pixels_per_metre: float = 200.0) -> torch.Tensor:
        """A top-down RGB float texture ``[3, H_px, W_px]`` in ``[0, 1]``.

        Asphalt on drivable tiles, white edge lines, dashed yellow centre lines, red stop lines
        at junction entries; floor, grass and bare asphalt elsewhere (see
        :func:`~torchrl_upms.envs.lane.maps.texture.render_texture`). Painted once per resolution
        (a live view draws it every step); a copy is returned.
        """
        cache = self.__dict__.setdefault("_textures", {})
        key = float(pixels_per_metre)
        if key not in cache:
            cache[key] = render_texture(self, key)
        return cache[key].clone()


def parse_map_yaml(text: str, source: str = "<map>") -> tuple[list[list[str]], float]:
    """The tile rows and tile size of a Duckietown map YAML document.

    Args:
        text: the YAML text: a ``tiles`` list of rows and, optionally, ``tile_size``.
        source: where it came from, for errors.

    Raises:
        ValueError: no ``tiles`` grid.

    Examples:
        >>> parse_map_yaml("tiles:\\n- [floor, straight/N]\\ntile_size: 0.6\\n")
        ([['floor', 'straight/N']], 0.6)
    """
    data = yaml.safe_load(text)
    if not isinstance(data, dict) or "tiles" not in data:
        raise ValueError(f"{source} has no 'tiles' grid.")
    tiles = [[str(t) for t in row] for row in data["tiles"]]
    return tiles, float(data.get("tile_size", TILE_SIZE))


def load_map(name_or_path: str | Path, **kwargs) -> TileMap:
    """A built-in map by name (see ``BUILTIN_MAPS``) or a Duckietown map YAML file.

    Args:
        name_or_path: a name of ``BUILTIN_MAPS`` or the path of a ``.yaml``/``.yml`` file.
        **kwargs: passed on to :class:`TileMap` (``tile_size`` overrides the file's).

    Raises:
        ValueError: an unknown name (the built-in names are listed) or a malformed file.

    Examples:
        >>> load_map("udem1").grid_size
        (8, 7)
    """
    name = str(name_or_path)
    path = Path(name)
    if name in BUILTIN_MAPS:
        text = (files(__package__) / "maps_data" / f"{name}.yaml").read_text()
    elif path.suffix in (".yaml", ".yml") and path.exists():
        name, text = path.stem, path.read_text()
    else:
        raise ValueError(
            f"Unknown map {name!r}: choose one of {sorted(BUILTIN_MAPS)} or give the path of a "
            "Duckietown map YAML file."
        )
    tiles, tile_size = parse_map_yaml(text, str(name_or_path))
    kwargs.setdefault("tile_size", tile_size)
    return TileMap(tiles, name=name, **kwargs)
