"""The top-down texture of a tile map: road markings drawn per tile in its canonical frame.

Each texture pixel is mapped into its tile's canonical (orientation S) frame, in tile units
about the tile centre, where each kind's markings are simple shapes: lines along ``z`` on
straight tiles, rings about the inside corner on curves, corner arcs and stop lines at
junctions.

Examples:
    >>> from torchrl_upms.envs.lane.maps.tile_map import load_map
    >>> m = load_map("loop_empty")
    >>> render_texture(m, 10.0).shape  # 8 x 7 tiles of 0.585 m at 10 pixels per metre
    torch.Size([3, 41, 47])
"""

from __future__ import annotations

import torch

from torchrl_upms.envs.lane.maps.tiles import KINDS

# Colours (RGB in [0, 1]).
ROAD = (0.16, 0.16, 0.18)
WHITE = (0.93, 0.93, 0.93)
YELLOW = (0.95, 0.78, 0.10)
RED = (0.80, 0.10, 0.10)
FLOOR_A, FLOOR_B = (0.62, 0.58, 0.52), (0.56, 0.52, 0.47)
GRASS = (0.30, 0.52, 0.22)
ASPHALT = (0.28, 0.28, 0.30)

# Marking geometry, in tiles.
WHITE_IN, WHITE_OUT = 0.40, 0.48  # |offset from road centre| of the edge line
YELLOW_HALF = 0.022  # half width of the centre line
DASH_PERIOD = 1 / 3  # dashes per tile length: 3
STOP_IN, STOP_OUT = 0.40, 0.47  # distance of the stop line from the tile centre


def _band(x: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
    return (x >= lo) & (x <= hi)


def _dashed(arc: torch.Tensor) -> torch.Tensor:
    return torch.remainder(arc, DASH_PERIOD) < DASH_PERIOD / 2


def _straight(u: torch.Tensor, w: torch.Tensor):
    white = _band(u.abs(), WHITE_IN, WHITE_OUT)
    yellow = (u.abs() < YELLOW_HALF) & _dashed(w + 0.5)
    return white, yellow, torch.zeros_like(white)


def _ring(u: torch.Tensor, w: torch.Tensor, cu: float, cw: float):
    r = torch.hypot(u - cu, w - cw)
    theta = torch.atan2(w - cw, u - cu)
    white = _band(r, 0.5 + WHITE_IN, 0.5 + WHITE_OUT) | _band(r, 0.5 - WHITE_OUT, 0.5 - WHITE_IN)
    yellow = ((r - 0.5).abs() < YELLOW_HALF) & _dashed(theta * 0.5)
    return white, yellow, torch.zeros_like(white)


def _corner_arcs(u: torch.Tensor, w: torch.Tensor, corners) -> torch.Tensor:
    white = torch.zeros_like(u, dtype=torch.bool)
    for cu, cw in corners:
        r = torch.hypot(u - cu, w - cw)
        white |= _band(r, 0.5 - WHITE_OUT, 0.5 - WHITE_IN)
    return white


def _stop_lines(u: torch.Tensor, w: torch.Tensor, entries: str) -> torch.Tensor:
    """Red bars across the right lane of each entry: n(orth), s(outh), e(ast), w(est) edges."""
    red = torch.zeros_like(u, dtype=torch.bool)
    if "n" in entries:  # enters heading +z, right lane at u < 0
        red |= _band(-w, STOP_IN, STOP_OUT) & _band(u, -WHITE_IN, 0)
    if "s" in entries:  # heading -z, right lane at u > 0
        red |= _band(w, STOP_IN, STOP_OUT) & _band(u, 0, WHITE_IN)
    if "e" in entries:  # heading -x, right lane at w < 0
        red |= _band(u, STOP_IN, STOP_OUT) & _band(w, -WHITE_IN, 0)
    if "w" in entries:  # heading +x, right lane at w > 0
        red |= _band(-u, STOP_IN, STOP_OUT) & _band(w, 0, WHITE_IN)
    return red


def _three_way(u: torch.Tensor, w: torch.Tensor):
    white = _band(-u, WHITE_IN, WHITE_OUT) | _corner_arcs(u, w, [(0.5, -0.5), (0.5, 0.5)])
    return white, torch.zeros_like(white), _stop_lines(u, w, "nse")


def _four_way(u: torch.Tensor, w: torch.Tensor):
    corners = [(0.5, -0.5), (0.5, 0.5), (-0.5, -0.5), (-0.5, 0.5)]
    white = _corner_arcs(u, w, corners)
    return white, torch.zeros_like(white), _stop_lines(u, w, "nsew")


_MARKINGS = {
    "straight": _straight,
    "curve_left": lambda u, w: _ring(u, w, 0.5, -0.5),
    "curve_right": lambda u, w: _ring(u, w, -0.5, -0.5),
    "3way_left": _three_way,
    "3way_right": _three_way,
    "4way": _four_way,
}


def _paint(image: torch.Tensor, mask: torch.Tensor, colour) -> None:
    image[:, mask] = torch.tensor(colour, dtype=image.dtype).unsqueeze(-1)


def render_texture(tile_map, pixels_per_metre: float = 200.0) -> torch.Tensor:
    """Draws a tile map top-down.

    Asphalt on drivable tiles, white edge lines, dashed yellow centre lines, red stop lines at
    junction entries; a floor checker, grass and bare asphalt elsewhere.

    Args:
        tile_map: a :class:`~torchrl_upms.envs.lane.maps.tile_map.TileMap` (read: ``extent``,
            ``tile_size``, ``width``, ``height``, ``kind_index``, ``orientation``).
        pixels_per_metre: the resolution.

    Returns:
        RGB ``[3, H_px, W_px]`` float in ``[0, 1]``; pixel rows follow ``z``, columns ``x``.

    Examples:
        >>> from torchrl_upms.envs.lane.maps.tile_map import load_map
        >>> image = render_texture(load_map("udem1"), 20.0)
        >>> image.shape, bool(image.min() >= 0), bool(image.max() <= 1)
        (torch.Size([3, 82, 94]), True, True)
    """
    x_max, z_max = tile_map.extent
    w_px, h_px = round(x_max * pixels_per_metre), round(z_max * pixels_per_metre)
    xs = (torch.arange(w_px, dtype=torch.float32) + 0.5) / pixels_per_metre
    zs = (torch.arange(h_px, dtype=torch.float32) + 0.5) / pixels_per_metre
    z, x = torch.meshgrid(zs, xs, indexing="ij")
    ts = tile_map.tile_size
    i = (x / ts).floor().long().clamp(0, tile_map.width - 1)
    j = (z / ts).floor().long().clamp(0, tile_map.height - 1)
    lx, lz = x / ts - i - 0.5, z / ts - j - 0.5  # tile-local, tiles, about the centre
    kind = tile_map.kind_index[j, i]
    k = tile_map.orientation[j, i]
    # Into the canonical S frame: undo the rotation by k quarter turns.
    cos = torch.tensor([1.0, 0.0, -1.0, 0.0])[k]
    sin = torch.tensor([0.0, 1.0, 0.0, -1.0])[k]
    u = lx * cos - lz * sin
    w = lx * sin + lz * cos

    image = torch.empty(3, h_px, w_px)
    checker = ((x / 0.1).floor() + (z / 0.1).floor()).remainder(2) == 0
    _paint(image, checker, FLOOR_A)
    _paint(image, ~checker, FLOOR_B)
    _paint(image, kind == KINDS.index("grass"), GRASS)
    _paint(image, kind == KINDS.index("asphalt"), ASPHALT)
    for name, markings in _MARKINGS.items():
        on = kind == KINDS.index(name)
        if not bool(on.any()):
            continue
        _paint(image, on, ROAD)
        white, yellow, red = markings(u, w)
        _paint(image, on & white, WHITE)
        _paint(image, on & yellow, YELLOW)
        _paint(image, on & red, RED)
    return image
