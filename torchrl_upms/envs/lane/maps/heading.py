"""Headings in Duckietown's world frame: angle wrapping and the forward and right vectors.

A heading ``a`` points along ``(cos a, -sin a)`` in the ``(x, z)`` plane; positive ``a`` turns
left. A unit tangent ``t`` has the heading ``atan2(-t_z, t_x)`` and its right is
``(-t_z, t_x)``. Every env and teacher of the lane-following family uses these helpers.

Examples:
    >>> import math, torch
    >>> wrap_angle(torch.tensor([3 * math.pi / 2]))
    tensor([-1.5708])
    >>> heading_vector(torch.tensor(0.0)), right_vector(torch.tensor(0.0))
    (tensor([1., -0.]), tensor([0., 1.]))
"""

from __future__ import annotations

import math

import torch


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """``angle`` wrapped to ``[-pi, pi)`` (works on tensors and numpy arrays)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def heading_vector(angle: torch.Tensor) -> torch.Tensor:
    """``(cos a, -sin a)`` ``[..., 2]``: where a robot with heading ``a`` looks."""
    return torch.stack([torch.cos(angle), -torch.sin(angle)], -1)


def right_vector(angle: torch.Tensor) -> torch.Tensor:
    """``(sin a, cos a)`` ``[..., 2]``: the right of a robot with heading ``a``."""
    return torch.stack([torch.sin(angle), torch.cos(angle)], -1)


def tangent_heading(tangent: torch.Tensor) -> torch.Tensor:
    """The heading ``[...]`` of unit tangents ``[..., 2]``."""
    return torch.atan2(-tangent[..., 1], tangent[..., 0])


def tangent_right(tangent: torch.Tensor) -> torch.Tensor:
    """The right ``(-t_z, t_x)`` ``[..., 2]`` of unit tangents ``[..., 2]``."""
    return torch.stack([-tangent[..., 1], tangent[..., 0]], -1)
