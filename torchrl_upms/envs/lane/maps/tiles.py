"""Duckietown tiles: their kinds, orientations, lane curves and the robot's footprint.

A tile is a kind and an orientation, written ``"kind/D"`` as in Duckietown's map YAML files;
the orientation ``D`` (one of ``S``, ``E``, ``N``, ``W``) is the quarter turn that takes the
kind's canonical (``S``) frame to the world. In the canonical frame, in tile units about the
tile centre, each drivable kind carries cubic Bezier lane curves, one per lane and turn; the
first curve of every kind is the right lane entering from the north edge.

Tile ``(i, j)`` (column ``i``, row ``j``; row 0 is a YAML file's first row) spans
``[i, i+1) x [j, j+1)`` tiles in the world's ``(x, z)`` plane.

Examples:
    >>> parse_tile("curve_left/W")
    ('curve_left', 3)
    >>> canonical_curves("straight", 0)[0]  # right lane, entering from the north edge
    tensor([[-0.2000, -0.5000],
            [-0.2000, -0.2500],
            [-0.2000,  0.2500],
            [-0.2000,  0.5000]], dtype=torch.float64)
"""

from __future__ import annotations

import math

import torch

TILE_SIZE = 0.585  # metres
DIRECTIONS = ("S", "E", "N", "W")  # orientation index k rotates the S frame by k * 90 deg
DRIVABLE_KINDS = ("straight", "curve_left", "curve_right", "3way_left", "3way_right", "4way")
OTHER_KINDS = ("floor", "grass", "asphalt", "empty")
KINDS = DRIVABLE_KINDS + OTHER_KINDS
MAX_CURVES = 12  # lane curves of the busiest kind (4way)
LANE_OFFSET = 0.2  # lane centre from the road centre, in tiles

# Robot geometry (metres) used by the pose check, as in the Duckietown simulator.
ROBOT_WIDTH = 0.15
ROBOT_LENGTH = 0.18
CAMERA_FORWARD = 0.066  # camera ahead of the rotation centre
CENTER_BACK = ROBOT_LENGTH / 2 - CAMERA_FORWARD  # geometric centre behind the rotation centre

# Canonical (orientation S) control points of each drivable kind, in tiles, (x, z) about the
# tile centre. The first curve of every kind is the right lane entering from the north edge.
_STRAIGHT = [
    [(-0.20, -0.50), (-0.20, -0.25), (-0.20, 0.25), (-0.20, 0.50)],
    [(0.20, 0.50), (0.20, 0.25), (0.20, -0.25), (0.20, -0.50)],
]
_CURVE_LEFT = [
    [(-0.20, -0.50), (-0.20, 0.00), (0.00, 0.20), (0.50, 0.20)],
    [(0.50, -0.20), (0.30, -0.20), (0.20, -0.30), (0.20, -0.50)],
]
_CURVE_RIGHT = [
    [(-0.20, -0.50), (-0.20, -0.20), (-0.30, -0.20), (-0.50, -0.20)],
    [(-0.50, 0.20), (-0.30, 0.20), (0.30, 0.00), (0.20, -0.50)],
]
_THREEWAY = [
    _STRAIGHT[0],
    _CURVE_LEFT[0],
    _STRAIGHT[1],
    [(0.50, -0.20), (0.30, -0.20), (0.20, -0.20), (0.20, -0.50)],
    [(0.20, 0.50), (0.20, 0.20), (0.30, 0.20), (0.50, 0.20)],
    [(0.50, -0.20), (0.30, -0.20), (-0.20, 0.00), (-0.20, 0.50)],
]
_FOURWAY_SIDE = [_CURVE_LEFT[0], _STRAIGHT[0], _CURVE_RIGHT[0]]  # repeated on all four sides
_CANONICAL = {
    "straight": _STRAIGHT,
    "curve_left": _CURVE_LEFT,
    "curve_right": _CURVE_RIGHT,
    "3way_left": _THREEWAY,
    "3way_right": _THREEWAY,
}


def parse_tile(text: str) -> tuple[str, int]:
    """A tile's kind and orientation index (into ``DIRECTIONS``).

    A tile written without an orientation faces ``E``; any 4-way name means ``"4way"``.

    Args:
        text: a map YAML tile, such as ``"curve_left/W"`` or ``"floor"``.

    Raises:
        ValueError: an unknown kind or orientation (the known ones are listed).

    Examples:
        >>> parse_tile(" straight / N ")
        ('straight', 2)
        >>> parse_tile("grass")
        ('grass', 1)
    """
    text = text.strip()
    if "/" in text:
        kind, orient = (s.strip() for s in text.split("/"))
    else:
        kind, orient = ("4way" if "4" in text else text), "E"
    if kind not in KINDS:
        raise ValueError(f"Unknown tile kind {kind!r} in {text!r}; known kinds: {KINDS}.")
    if orient not in DIRECTIONS:
        raise ValueError(f"Unknown orientation {orient!r} in {text!r}; choose one of {DIRECTIONS}.")
    return kind, DIRECTIONS.index(orient)


def _rotate(points: torch.Tensor, k: int) -> torch.Tensor:
    """Rotates canonical ``(x, z)`` points by orientation index ``k`` (S, E, N, W)."""
    theta = k * math.pi / 2
    c, s = round(math.cos(theta)), round(math.sin(theta))
    x, z = points[..., 0], points[..., 1]
    return torch.stack([x * c + z * s, -x * s + z * c], -1)


def canonical_curves(kind: str, k: int) -> torch.Tensor:
    """The lane curves of a drivable tile, turned by its orientation.

    Args:
        kind: one of ``DRIVABLE_KINDS``.
        k: the orientation index (``DIRECTIONS.index("E")`` for ``E``); a 4-way tile looks the
            same in every orientation.

    Returns:
        Control points ``[C, 4, 2]`` float64, in tiles about the tile centre.

    Examples:
        >>> canonical_curves("curve_left", 1)[0, 0]  # facing E, the right lane enters at W
        tensor([-0.5000,  0.2000], dtype=torch.float64)
        >>> canonical_curves("4way", 0).shape
        torch.Size([12, 4, 2])
    """
    if kind == "4way":
        side = torch.tensor(_FOURWAY_SIDE, dtype=torch.float64)
        return torch.cat([_rotate(side, r) for r in range(4)])
    return _rotate(torch.tensor(_CANONICAL[kind], dtype=torch.float64), k)


def grid_curves(
    tiles: list[list[tuple[str, int]]], tile_size: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Every tile's lane curves placed on the grid, in metres.

    Args:
        tiles: rows of parsed tiles ``(kind, k)``, top row first.
        tile_size: the tile edge in metres.

    Returns:
        ``(curves, valid)``: control points ``[H, W, MAX_CURVES, 4, 2]`` float64 (zeros where
        a tile has fewer curves) and which of them exist, bool ``[H, W, MAX_CURVES]``.

    Examples:
        >>> curves, valid = grid_curves([[("floor", 1), ("straight", 2)]], 1.0)
        >>> valid.sum(-1).tolist()
        [[0, 2]]
        >>> curves[0, 1, 0, 0].tolist()  # facing N, the right lane enters at the south edge
        [1.7, 1.0]
    """
    height, width = len(tiles), len(tiles[0])
    curves = torch.zeros(height, width, MAX_CURVES, 4, 2, dtype=torch.float64)
    valid = torch.zeros(height, width, MAX_CURVES, dtype=torch.bool)
    for j, row in enumerate(tiles):
        for i, (kind, k) in enumerate(row):
            if kind in DRIVABLE_KINDS:
                c = canonical_curves(kind, k)
                centre = torch.tensor([i + 0.5, j + 0.5], dtype=torch.float64)
                curves[j, i, : len(c)] = (c + centre) * tile_size
                valid[j, i, : len(c)] = True
    return curves, valid


def tile_index(
    xz: torch.Tensor, tile_size: float, width: int, height: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The tile under each point of a ``width`` x ``height`` grid.

    Args:
        xz: points ``[..., 2]`` in metres.
        tile_size: the tile edge in metres.
        width: the grid's width in tiles.
        height: the grid's height in tiles.

    Returns:
        ``(i, j, inside)``: column and row ``[...]`` (clamped into the grid) and whether the
        point lies inside the grid at all.

    Examples:
        >>> i, j, inside = tile_index(torch.tensor([[0.7, 0.1], [-0.1, 0.1]]), 0.585, 2, 1)
        >>> i.tolist(), j.tolist(), inside.tolist()
        ([1, 0], [0, 0], [True, False])
    """
    ij = torch.floor(xz / tile_size).long()
    i, j = ij[..., 0], ij[..., 1]
    inside = (i >= 0) & (i < width) & (j >= 0) & (j < height)
    return i.clamp(0, width - 1), j.clamp(0, height - 1), inside
