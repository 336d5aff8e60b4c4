"""The top-down view of a lane-following map: the texture, the route and every robot.

Examples:
    >>> import torch
    >>> from torchrl_upms.envs.lane.maps.tile_map import load_map
    >>> m = load_map("loop_empty")
    >>> frame = render_topdown(m, torch.tensor([[0.9, 1.5]]), torch.zeros(1), 20.0)
    >>> frame.shape, frame.dtype
    (torch.Size([82, 94, 3]), torch.uint8)
"""

from __future__ import annotations

import torch

from torchrl_upms.envs.lane.maps.heading import heading_vector
from torchrl_upms.envs.lane.maps.tile_map import TileMap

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
    ij = (tile_map.route.points * pixels_per_metre).long()
    ij[:, 0].clamp_(0, w - 1)
    ij[:, 1].clamp_(0, h - 1)
    tex[:, ij[:, 1], ij[:, 0]] = torch.tensor(ROUTE_COLOUR).unsqueeze(-1)
    pos, angle = pos.cpu(), angle.cpu()
    colours = torch.tensor(ROBOT_COLOURS)
    reach = int(0.1 * pixels_per_metre) + 2  # pixels around a robot its disc and nose cover
    for k in range(len(pos)):  # drawing, not a hot path: a handful of robots, a patch each
        ci, cj = int(pos[k, 0] * pixels_per_metre), int(pos[k, 1] * pixels_per_metre)
        i0, i1 = max(ci - reach, 0), min(ci + reach, w)
        j0, j1 = max(cj - reach, 0), min(cj + reach, h)
        if i0 >= i1 or j0 >= j1:
            continue
        z = ((torch.arange(j0, j1) + 0.5) / pixels_per_metre).unsqueeze(1)
        x = ((torch.arange(i0, i1) + 0.5) / pixels_per_metre).unsqueeze(0)
        patch = tex[:, j0:j1, i0:i1]
        body = torch.hypot(x - pos[k, 0], z - pos[k, 1]) < 0.06
        nose_xz = pos[k] + 0.07 * heading_vector(angle[k])
        nose = torch.hypot(x - nose_xz[0], z - nose_xz[1]) < 0.025
        patch[:, body] = colours[k % len(colours)].unsqueeze(-1)
        patch[:, nose] = 1.0
    return (tex.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).contiguous()
