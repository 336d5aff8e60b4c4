"""Duckietown-style tile maps: lane curves, drivable area, lane pose, route and texture.

A map is a grid of tiles (0.585 m), each a kind and an orientation (the direction in which a
robot is expected to drive on it), as in Duckietown's map YAML files. Tile ``(i, j)`` (column
``i``, row ``j``; row 0 is the YAML's first row) spans ``[i, i+1) x [j, j+1)`` tiles in the
world's ``(x, z)`` plane. A heading ``a`` points along ``(cos a, -sin a)``; positive ``a`` turns
left.

The lane geometry follows the simulator's: each drivable tile carries cubic Bezier curves
(one per lane and turn) in a canonical tile frame, rotated by its orientation; the lane pose of
a robot is measured against the curve of its tile whose chord best aligns with its heading, at
the point a bisection on ``t`` finds (the simulator's own search), so the numbers agree with
the real simulator (see ``tests/test_maps.py`` against the ground-truth CSVs).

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
from pathlib import Path

import torch

TILE_SIZE = 0.585
DIRECTIONS = ("S", "E", "N", "W")  # orientation index k rotates the S frame by k * 90 deg
DRIVABLE_KINDS = ("straight", "curve_left", "curve_right", "3way_left", "3way_right", "4way")
OTHER_KINDS = ("floor", "grass", "asphalt", "empty")
KINDS = DRIVABLE_KINDS + OTHER_KINDS
MAX_CURVES = 12

# Robot geometry (metres) used by the pose check, as in the Duckietown simulator.
ROBOT_WIDTH = 0.15
ROBOT_LENGTH = 0.18
CAMERA_FORWARD = 0.066  # camera ahead of the rotation centre
CENTER_BACK = ROBOT_LENGTH / 2 - CAMERA_FORWARD  # geometric centre behind the rotation centre
LANE_OFFSET = 0.2  # lane centre from the road centre, in tiles

# Built-in layouts (transcribed from Duckietown's gd1 maps). Rows top to bottom.
BUILTIN_MAPS: dict[str, list[list[str]]] = {
    "loop_empty": [
        ["floor"] * 8,
        [
            "floor",
            "curve_left/W",
            "straight/W",
            "straight/W",
            "straight/W",
            "straight/W",
            "curve_left/N",
            "floor",
        ],
        ["floor", "straight/S", "floor", "floor", "floor", "floor", "straight/N", "floor"],
        ["floor", "straight/S", "floor", "floor", "floor", "floor", "straight/N", "floor"],
        [
            "floor",
            "straight/S",
            "floor",
            "floor",
            "curve_right/N",
            "straight/E",
            "curve_left/E",
            "floor",
        ],
        [
            "floor",
            "curve_left/S",
            "straight/E",
            "straight/E",
            "curve_left/E",
            "floor",
            "floor",
            "floor",
        ],
        ["floor"] * 8,
    ],
    "udem1": [
        ["floor"] * 8,
        [
            "floor",
            "curve_left/W",
            "straight/W",
            "3way_left/W",
            "straight/W",
            "straight/W",
            "curve_left/N",
            "asphalt",
        ],
        [
            "floor",
            "straight/S",
            "grass",
            "straight/N",
            "asphalt",
            "asphalt",
            "straight/N",
            "asphalt",
        ],
        [
            "floor",
            "3way_left/S",
            "straight/W",
            "3way_left/N",
            "asphalt",
            "asphalt",
            "straight/N",
            "asphalt",
        ],
        [
            "floor",
            "straight/S",
            "grass",
            "straight/N",
            "asphalt",
            "curve_right/N",
            "curve_left/E",
            "asphalt",
        ],
        [
            "floor",
            "curve_left/S",
            "straight/E",
            "3way_left/E",
            "straight/E",
            "curve_left/E",
            "asphalt",
            "asphalt",
        ],
        ["floor"] * 8,
    ],
}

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
_FOURWAY_SIDE = [_CURVE_LEFT[0], _STRAIGHT[0], _CURVE_RIGHT[0]]
_CANONICAL = {
    "straight": _STRAIGHT,
    "curve_left": _CURVE_LEFT,
    "curve_right": _CURVE_RIGHT,
    "3way_left": _THREEWAY,
    "3way_right": _THREEWAY,
}


def _rotate(points: torch.Tensor, k: int) -> torch.Tensor:
    """Rotates canonical ``(x, z)`` points by orientation index ``k`` (S, E, N, W)."""
    theta = k * math.pi / 2
    c, s = round(math.cos(theta)), round(math.sin(theta))
    x, z = points[..., 0], points[..., 1]
    return torch.stack([x * c + z * s, -x * s + z * c], -1)


def _canonical_curves(kind: str, k: int) -> torch.Tensor:
    """Control points ``[C, 4, 2]`` of a tile kind in its own frame (tiles, centred)."""
    if kind == "4way":
        side = torch.tensor(_FOURWAY_SIDE, dtype=torch.float64)
        return torch.cat([_rotate(side, r) for r in range(4)])
    return _rotate(torch.tensor(_CANONICAL[kind], dtype=torch.float64), k)


def bezier_point(cps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Cubic Bezier ``B(t)``; ``cps`` is ``[..., 4, 2]`` and ``t`` is ``[...]``."""
    t = t.unsqueeze(-1)
    u = 1 - t
    return (
        u**3 * cps[..., 0, :]
        + 3 * t * u**2 * cps[..., 1, :]
        + 3 * t**2 * u * cps[..., 2, :]
        + t**3 * cps[..., 3, :]
    )


def bezier_tangent(cps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Unit tangent ``B'(t) / |B'(t)|``."""
    t = t.unsqueeze(-1)
    u = 1 - t
    d = (
        3 * u**2 * (cps[..., 1, :] - cps[..., 0, :])
        + 6 * u * t * (cps[..., 2, :] - cps[..., 1, :])
        + 3 * t**2 * (cps[..., 3, :] - cps[..., 2, :])
    )
    return d / d.norm(dim=-1, keepdim=True)


LUT_LEVELS = 8  # the simulator's bisection depth
LUT_SIZE = 2**LUT_LEVELS + 1  # every t the bisection can visit: k / 256


def bezier_closest_t_lut(lut: torch.Tensor, curve: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """The simulator's closest-point search: bisection on ``t`` towards the nearer end.

    Eight levels, each comparing the distances from ``p`` to the interval's two ends; the
    ends are read from precomputed curve points instead of evaluating the Bezier curve.

    Args:
        lut: ``[K * LUT_SIZE, 2]``: each curve's points at ``t = k / 256``.
        curve: ``[N]`` long: which curve of ``lut`` each query uses.
        p: ``[N, 2]`` query points.
    """
    base = curve * LUT_SIZE
    lo = torch.zeros_like(curve)
    hi = torch.full_like(curve, LUT_SIZE - 1)
    for _ in range(LUT_LEVELS):
        ends = lut[base + torch.stack([lo, hi])]  # [2, N, 2]
        d2 = (ends - p).pow(2).sum(-1)
        mid = (lo + hi) // 2
        nearer_lo = d2[0] < d2[1]
        hi = torch.where(nearer_lo, mid, hi)
        lo = torch.where(nearer_lo, lo, mid)
    return (lo + hi).to(p.dtype) / (2 * (LUT_SIZE - 1))


def heading_vector(angle: torch.Tensor) -> torch.Tensor:
    """``(cos a, -sin a)``: where a robot with heading ``a`` looks."""
    return torch.stack([torch.cos(angle), -torch.sin(angle)], -1)


def right_vector(angle: torch.Tensor) -> torch.Tensor:
    """``(sin a, cos a)``: the robot's right."""
    return torch.stack([torch.sin(angle), torch.cos(angle)], -1)


def parse_tile(text: str) -> tuple[str, int]:
    """``"curve_left/W"`` -> ``("curve_left", 3)``; a tile without orientation faces E."""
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


@dataclass
class Route:
    """A closed polyline along the right-lane centre: points, unit tangents, arc length."""

    points: torch.Tensor  # [M, 2] metres
    tangents: torch.Tensor  # [M, 2]
    s: torch.Tensor  # [M] arc length at each point
    length: float  # closed length
    curvature: torch.Tensor  # [M] signed (left > 0), 1/m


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
        >>> m.grid_size
        (2, 2)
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
        curves = torch.zeros(self.height, self.width, MAX_CURVES, 4, 2, dtype=torch.float64)
        valid = torch.zeros(self.height, self.width, MAX_CURVES, dtype=torch.bool)
        for j, row in enumerate(self.tiles):
            for i, (kind, k) in enumerate(row):
                if kind in DRIVABLE_KINDS:
                    c = _canonical_curves(kind, k)
                    centre = torch.tensor([i + 0.5, j + 0.5], dtype=torch.float64)
                    curves[j, i, : len(c)] = (c + centre) * self.tile_size
                    valid[j, i, : len(c)] = True
        self.curves = curves  # [H, W, C, 4, 2] metres
        self.curve_valid = valid  # [H, W, C]
        t = torch.linspace(0, 1, LUT_SIZE, dtype=torch.float64)
        self.curve_lut = bezier_point(curves.unsqueeze(-3), t)  # [H, W, C, LUT_SIZE, 2]
        self.route = self._build_route(route_start)

    # ------------------------------------------------------------------ geometry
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
        ij = torch.floor(xz / self.tile_size).long()
        i, j = ij[..., 0], ij[..., 1]
        inside = (i >= 0) & (i < self.width) & (j >= 0) & (j < self.height)
        return i.clamp(0, self.width - 1), j.clamp(0, self.height - 1), inside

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

    def lane_pose(self, xz: torch.Tensor, angle: torch.Tensor) -> dict[str, torch.Tensor]:
        """The simulator's lane pose against the curve its heading selects.

        Args:
            xz: positions ``[N, 2]`` (metres).
            angle: headings ``[N]`` (radians).

        Returns:
            A dict of ``[N]`` tensors: ``in_lane`` (bool: on a drivable tile), ``dist`` (signed,
            > 0 right of the curve), ``dot_dir`` (cosine heading/tangent), ``angle_rad`` (signed,
            > 0 heading right of the tangent), and ``point``/``tangent`` ``[N, 2]``. Off-lane
            rows hold zeros.
        """
        dtype = xz.dtype
        angle = angle.to(dtype)
        i, j, inside = self.tile_coords(xz)
        in_lane = inside & self.drivable_tiles.to(xz.device)[j, i]
        cps = self._curves_as(xz)[j, i]  # [N, C, 4, 2]
        valid = self.curve_valid.to(xz.device)[j, i]
        direction = heading_vector(angle)
        chords = cps[..., 3, :] - cps[..., 0, :]
        dots = (chords * direction.unsqueeze(-2)).sum(-1).masked_fill(~valid, -math.inf)
        best = dots.argmax(-1)
        cps = cps[torch.arange(len(best), device=xz.device), best]  # [N, 4, 2]
        curve = (j * self.width + i) * MAX_CURVES + best
        t = bezier_closest_t_lut(self._lut_as(xz), curve, xz)
        point, tangent = bezier_point(cps, t), bezier_tangent(cps, t)
        dot_dir = (direction * tangent).sum(-1).clamp(-1.0, 1.0)
        right = torch.stack([-tangent[..., 1], tangent[..., 0]], -1)
        dist = ((xz - point) * right).sum(-1)
        angle_rad = torch.acos(dot_dir)
        angle_rad = torch.where((direction * right).sum(-1) < 0, -angle_rad, angle_rad)
        zero = torch.zeros_like(dist)
        return {
            "in_lane": in_lane,
            "dist": torch.where(in_lane, dist, zero).to(dtype),
            "dot_dir": torch.where(in_lane, dot_dir, zero).to(dtype),
            "angle_rad": torch.where(in_lane, angle_rad, zero).to(dtype),
            "point": torch.where(in_lane.unsqueeze(-1), point, 0.0).to(dtype),
            "tangent": torch.where(in_lane.unsqueeze(-1), tangent, 0.0).to(dtype),
        }

    def _curves_as(self, like: torch.Tensor) -> torch.Tensor:
        """The control points in ``like``'s dtype and device (cached)."""
        return self._cached("curves", like)

    def _lut_as(self, like: torch.Tensor) -> torch.Tensor:
        """The curves' bisection points ``[H * W * C * LUT_SIZE, 2]``, like ``like`` (cached)."""
        return self._cached("curve_lut", like).reshape(-1, 2)

    def _cached(self, name: str, like: torch.Tensor) -> torch.Tensor:
        key = (name, like.dtype, like.device)
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            cache[key] = getattr(self, name).to(device=like.device, dtype=like.dtype)
        return cache[key]

    # --------------------------------------------------------------------- route
    def _build_route(self, start: tuple[int, int] | None, samples: int = 64) -> Route:
        """Chains right-lane curves tile to tile (straight on at junctions) into a loop."""
        if start is None:
            j, i = (int(v) for v in self.drivable_tiles.nonzero()[0])
        else:
            i, j = start
            if not (0 <= i < self.width and 0 <= j < self.height) or not self.drivable_tiles[j, i]:
                raise ValueError(f"route_start={start!r} is not a drivable tile of {self.name!r}.")
        first = (i, j, 0)
        chain = [first]
        tol = 1e-6 * self.tile_size
        for _ in range(4 * self.width * self.height * MAX_CURVES):
            ci, cj, c = chain[-1]
            cps = self.curves[cj, ci, c]
            end, end_dir = cps[3], bezier_tangent(cps, torch.tensor(1.0, dtype=torch.float64))
            ni, nj, inside = self.tile_coords((end + 1e-3 * end_dir).unsqueeze(0))
            ni, nj = int(ni), int(nj)
            if not bool(inside) or not bool(self.drivable_tiles[nj, ni]):
                raise ValueError(
                    f"The route of {self.name!r} leaves the road at tile ({ci}, {cj}): it is not "
                    "a closed loop from its start tile."
                )
            cand = self.curves[nj, ni]
            ok = self.curve_valid[nj, ni] & ((cand[:, 0] - end).norm(dim=-1) < tol)
            if not bool(ok.any()):
                raise ValueError(f"No lane continues from tile ({ci}, {cj}) into ({ni}, {nj}).")
            chord = cand[:, 3] - cand[:, 0]
            align = (chord / chord.norm(dim=-1, keepdim=True) * end_dir).sum(-1)
            nxt = (ni, nj, int(align.masked_fill(~ok, -math.inf).argmax()))
            if nxt == first:
                break
            chain.append(nxt)
        else:
            raise ValueError(f"The route of {self.name!r} does not close.")
        # Route vertices of each tile visited exactly once (for the fast local projection).
        first = torch.full((self.height, self.width), -1, dtype=torch.long)
        visits = torch.zeros(self.height, self.width, dtype=torch.long)
        for n, (ci, cj, _) in enumerate(chain):
            visits[cj, ci] += 1
            if visits[cj, ci] == 1:
                first[cj, ci] = n * samples
        self.route_first = torch.where(visits == 1, first, -1)
        self.route_samples = samples
        t = torch.linspace(0, 1, samples + 1, dtype=torch.float64)[:-1]
        pts = torch.cat(
            [bezier_point(self.curves[cj, ci, c].expand(samples, 4, 2), t) for ci, cj, c in chain]
        )
        tan = torch.cat(
            [bezier_tangent(self.curves[cj, ci, c].expand(samples, 4, 2), t) for ci, cj, c in chain]
        )
        seg = (pts.roll(-1, 0) - pts).norm(dim=-1)
        s = torch.cat([torch.zeros(1, dtype=torch.float64), seg.cumsum(0)[:-1]])
        heading = torch.atan2(-tan[:, 1], tan[:, 0])
        dh = torch.remainder(heading.roll(-1) - heading + math.pi, 2 * math.pi) - math.pi
        curvature = dh / seg
        return Route(pts.float(), tan.float(), s.float(), float(seg.sum()), curvature.float())

    def route_projection(self, xz: torch.Tensor) -> dict[str, torch.Tensor]:
        """Projects points ``[N, 2]`` onto the route.

        Returns:
            A dict: ``index`` (closest route vertex), ``s`` (arc length of the projection),
            ``offset`` (signed, > 0 right of the route), ``point`` and ``tangent`` ``[N, 2]``.
        """
        pts = self.route.points.to(xz)
        m = len(pts)
        i, j, inside = self.tile_coords(xz)
        first = torch.where(inside, self.route_first.to(xz.device)[j, i], -1)
        # Local search: the tile's own route vertices and a margin into its neighbours.
        margin = self.route_samples // 4
        window = torch.arange(-margin, self.route_samples + margin, device=xz.device)
        cand = (first.clamp_min(0).unsqueeze(-1) + window) % m  # [N, K]
        d2 = (pts[cand] - xz.unsqueeze(-2)).pow(2).sum(-1)
        idx = cand.gather(-1, d2.argmin(-1, keepdim=True)).squeeze(-1)
        far = first < 0
        if bool(far.any()):  # off the route's tiles: search the whole route
            idx = idx.clone()
            idx[far] = torch.cdist(xz[far], pts).argmin(-1)
        a, b = pts[idx], pts[(idx + 1) % m]
        prev = pts[(idx - 1) % m]
        # Project onto the better of the two segments meeting at the closest vertex.
        seg_f, seg_b = b - a, a - prev
        tf = (((xz - a) * seg_f).sum(-1) / (seg_f * seg_f).sum(-1)).clamp(0, 1)
        tb = (((xz - prev) * seg_b).sum(-1) / (seg_b * seg_b).sum(-1)).clamp(0, 1)
        pf, pb = a + tf.unsqueeze(-1) * seg_f, prev + tb.unsqueeze(-1) * seg_b
        use_f = (xz - pf).norm(dim=-1) <= (xz - pb).norm(dim=-1)
        point = torch.where(use_f.unsqueeze(-1), pf, pb)
        seg = torch.where(use_f.unsqueeze(-1), seg_f, seg_b)
        s0 = self.route.s.to(xz)
        s = torch.where(
            use_f, s0[idx] + tf * seg_f.norm(dim=-1), s0[(idx - 1) % m] + tb * seg_b.norm(dim=-1)
        )
        tangent = seg / seg.norm(dim=-1, keepdim=True)
        right = torch.stack([-tangent[..., 1], tangent[..., 0]], -1)
        offset = ((xz - point) * right).sum(-1)
        return {
            "index": idx,
            "s": torch.remainder(s, self.route.length),
            "offset": offset,
            "point": point,
            "tangent": tangent,
        }

    def route_point(self, s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The route's point and unit tangent at arc length ``s`` (wrapped), ``[N, 2]`` each."""
        s = torch.remainder(s, self.route.length)
        s0 = self.route.s.to(s)
        idx = (torch.searchsorted(s0, s, right=True) - 1).clamp(min=0)
        m = len(s0)
        a, b = self.route.points.to(s)[idx], self.route.points.to(s)[(idx + 1) % m]
        seg = b - a
        frac = ((s - s0[idx]) / seg.norm(dim=-1).clamp_min(1e-9)).unsqueeze(-1)
        return a + frac * seg, seg / seg.norm(dim=-1, keepdim=True).clamp_min(1e-9)

    # ------------------------------------------------------------------- texture
    def texture(self, pixels_per_metre: float = 200.0) -> torch.Tensor:
        """A top-down RGB float texture ``[3, H_px, W_px]`` in ``[0, 1]``.

        Asphalt on drivable tiles, white edge lines, dashed yellow centre lines, red stop lines
        at junction entries; floor, grass and bare asphalt elsewhere.
        """
        from torchrl_upms.envs.texture import render_texture

        return render_texture(self, pixels_per_metre)


def load_map(name_or_path: str | Path, **kwargs) -> TileMap:
    """A built-in map by name (``"loop_empty"``, ``"udem1"``) or a Duckietown map YAML file.

    Raises:
        ValueError: an unknown name (the built-in names are listed) or a malformed file.

    Examples:
        >>> load_map("udem1").grid_size
        (8, 7)
    """
    name = str(name_or_path)
    if name in BUILTIN_MAPS:
        return TileMap(BUILTIN_MAPS[name], name=name, **kwargs)
    path = Path(name)
    if path.suffix in (".yaml", ".yml") and path.exists():
        import yaml

        data = yaml.safe_load(path.read_text())
        if not isinstance(data, dict) or "tiles" not in data:
            raise ValueError(f"{path} has no 'tiles' grid.")
        tiles = [[str(t) for t in row] for row in data["tiles"]]
        kwargs.setdefault("tile_size", float(data.get("tile_size", TILE_SIZE)))
        return TileMap(tiles, name=path.stem, **kwargs)
    raise ValueError(
        f"Unknown map {name!r}: choose one of {sorted(BUILTIN_MAPS)} or give the path of a "
        "Duckietown map YAML file."
    )
