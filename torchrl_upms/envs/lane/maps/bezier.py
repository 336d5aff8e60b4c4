"""Cubic Bezier curves in the plane: points, unit tangents and a closest-point search.

A curve is its four control points ``[..., 4, 2]``; batches of curves share the leading
dimensions. The closest-point search is a bisection on ``t`` that reads the curve's points at
``t = k / 256`` from a lookup table (:func:`bezier_lut`) instead of evaluating the curve.

Examples:
    >>> import torch
    >>> line = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    >>> bezier_point(line, torch.tensor(0.5)), bezier_tangent(line, torch.tensor(0.5))
    (tensor([1.5000, 0.0000]), tensor([1., 0.]))
"""

from __future__ import annotations

import torch

LUT_LEVELS = 8  # the bisection's depth
LUT_SIZE = 2**LUT_LEVELS + 1  # every t the bisection can visit: k / 256


def bezier_point(cps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The point ``B(t)`` of cubic Bezier curves.

    Args:
        cps: control points ``[..., 4, 2]``.
        t: curve parameters ``[...]`` in ``[0, 1]``.

    Returns:
        Points ``[..., 2]``.

    Examples:
        >>> cps = torch.tensor([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
        >>> bezier_point(cps, torch.tensor([0.0, 0.5, 1.0]).unsqueeze(-1)).squeeze(-2)
        tensor([[0.0000, 0.0000],
                [0.5000, 0.7500],
                [1.0000, 0.0000]])
    """
    t = t.unsqueeze(-1)
    u = 1 - t
    return (
        u**3 * cps[..., 0, :]
        + 3 * t * u**2 * cps[..., 1, :]
        + 3 * t**2 * u * cps[..., 2, :]
        + t**3 * cps[..., 3, :]
    )


def bezier_tangent(cps: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The unit tangent ``B'(t) / |B'(t)|`` of cubic Bezier curves.

    Args:
        cps: control points ``[..., 4, 2]``.
        t: curve parameters ``[...]`` in ``[0, 1]``.

    Returns:
        Unit vectors ``[..., 2]``.

    Examples:
        >>> cps = torch.tensor([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])
        >>> bezier_tangent(cps, torch.tensor(0.5))
        tensor([1., 0.])
    """
    t = t.unsqueeze(-1)
    u = 1 - t
    d = (
        3 * u**2 * (cps[..., 1, :] - cps[..., 0, :])
        + 6 * u * t * (cps[..., 2, :] - cps[..., 1, :])
        + 3 * t**2 * (cps[..., 3, :] - cps[..., 2, :])
    )
    return d / d.norm(dim=-1, keepdim=True)


def bezier_lut(cps: torch.Tensor) -> torch.Tensor:
    """The curves' points at every ``t`` the bisection can visit.

    Args:
        cps: control points ``[..., 4, 2]``.

    Returns:
        Points ``[..., LUT_SIZE, 2]`` at ``t = k / 256``, in ``cps``'s dtype.

    Examples:
        >>> line = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
        >>> bezier_lut(line).shape, bezier_lut(line)[128]
        (torch.Size([257, 2]), tensor([1.5000, 0.0000]))
    """
    t = torch.linspace(0, 1, LUT_SIZE, dtype=cps.dtype, device=cps.device)
    return bezier_point(cps.unsqueeze(-3), t)


def bezier_closest_t_lut(lut: torch.Tensor, curve: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    """The closest-point search of the Duckietown simulator: bisection towards the nearer end.

    Eight levels, each comparing the distances from ``p`` to the interval's two ends and
    keeping the half on the nearer end's side; the result is the last interval's middle. The
    ends are read from precomputed curve points (:func:`bezier_lut`).

    Args:
        lut: ``[K * LUT_SIZE, 2]``: the lookup tables of ``K`` curves, one after the other.
        curve: ``[N]`` long: which curve of ``lut`` each query uses.
        p: ``[N, 2]`` query points.

    Returns:
        ``t`` ``[N]`` in ``p``'s dtype.

    Examples:
        >>> line = torch.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
        >>> bezier_closest_t_lut(bezier_lut(line), torch.tensor([0]), torch.tensor([[0.75, 1.0]]))
        tensor([0.2520])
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
