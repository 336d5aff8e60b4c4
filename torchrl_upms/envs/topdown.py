"""The top-down view of a lane-following map: the texture, the route and every robot.

Examples:
    >>> import torch
    >>> from torchrl_upms.envs.maps import load_map
    >>> m = load_map("loop_empty")
    >>> frame = render_topdown(m, torch.tensor([[0.9, 1.5]]), torch.zeros(1), 20.0)
    >>> frame.shape, frame.dtype
    (torch.Size([82, 94, 3]), torch.uint8)
"""

from __future__ import annotations

import torch

from torchrl_upms.envs.heading import heading_vector
from torchrl_upms.envs.maps import TileMap

ROUTE_COLOUR = (0.2, 0.8, 0.9)
ROBOT_COLOURS = ((0.9, 0.2, 0.2), (0.2, 0.4, 0.95), (0.95, 0.6, 0.1), (0.6, 0.2, 0.8))


def render_topdown(
    tile_map: TileMap,
    pos: torch.Tensor,
    angle: torch.Tensor,
    pixels_per_metre: float = 100.0,
) -> torch.Tensor:
    """A top-down RGB uint8 frame ``[H, W, 3]`` of ``tile_map`` with robots at ``pos [N, 2]``
    heading ``angle [N]`` (a disc with a white nose each)."""
    tex = tile_map.texture(pixels_per_metre)
    _, h, w = tex.shape
    zs = (torch.arange(h) + 0.5) / pixels_per_metre
    xs = (torch.arange(w) + 0.5) / pixels_per_metre
    z, x = torch.meshgrid(zs, xs, indexing="ij")
    ij = (tile_map.route.points * pixels_per_metre).long()
    ij[:, 0].clamp_(0, w - 1)
    ij[:, 1].clamp_(0, h - 1)
    near_route = torch.zeros(h, w, dtype=torch.bool)
    near_route[ij[:, 1], ij[:, 0]] = True
    tex[:, near_route] = torch.tensor(ROUTE_COLOUR).unsqueeze(-1)
    pos, angle = pos.cpu(), angle.cpu()
    colours = torch.tensor(ROBOT_COLOURS)
    for k in range(len(pos)):  # drawing, not a hot path: a handful of robots
        body = torch.hypot(x - pos[k, 0], z - pos[k, 1]) < 0.06
        nose_xz = pos[k] + 0.07 * heading_vector(angle[k])
        nose = torch.hypot(x - nose_xz[0], z - nose_xz[1]) < 0.025
        tex[:, body] = colours[k % len(colours)].unsqueeze(-1)
        tex[:, nose] = 1.0
    return (tex.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).contiguous()
