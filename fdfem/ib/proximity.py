"""Which points lie within a radius of which body centre (numba, a bucket grid).

The forcing asks, for the probe points of eqs (3)-(4), which of them are inside or next
to a body other than their own (``ImmersedForcing._outside_bodies``): the pairs
(point, body) with |x - c_b| <= r_b, before the shapes' signed distance is evaluated
on those pairs only.  A k-d tree of the points built every step cost 1.5 of the 16 ms
that u_ib took with 50 disks (issue 8).  Here the balls' boxes are binned into a
uniform grid of buckets about one ball wide (``fdfem.ib.buckets.bin_boxes``), and each
point, read in order, tests the few balls of its bucket.  No dolfinx.
"""
from __future__ import annotations

import numba
import numpy as np

from fdfem.ib.buckets import bin_boxes, point_bucket, pushed

__all__ = ["points_within"]


@numba.njit(cache=True)
def _pairs(points: np.ndarray, centres: np.ndarray, radius: np.ndarray, origin: np.ndarray,
           size: float, shape: np.ndarray, strides: np.ndarray, offsets: np.ndarray,
           balls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pairs, point by point, from the balls binned into buckets (``offsets``,
    ``balls``: :func:`fdfem.ib.buckets.bin_boxes`)."""
    n, dim = points.shape
    found_p = np.empty(max(n, 16), np.int64)
    found_b = np.empty(max(n, 16), np.int64)
    count = 0
    for p in range(n):
        b = point_bucket(points, p, origin, size, shape, strides)
        if b < 0:
            continue
        for j in range(offsets[b], offsets[b + 1]):
            body = balls[j]
            s = 0.0
            for k in range(dim):
                d = points[p, k] - centres[body, k]
                s += d * d
            if np.sqrt(s) <= radius[body]:
                found_p, found_b, count = pushed(found_p, found_b, count, p, body)
    return found_p[:count], found_b[:count]


def points_within(points: np.ndarray, centres: np.ndarray,
                  radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(point, body): every pair with |points[p] - centres[b]| <= radius[b] (points
    (n, dim), centres (N, dim), radius (N,)), point by point."""
    points = np.ascontiguousarray(points, float)
    centres = np.ascontiguousarray(centres, float)
    radius = np.ascontiguousarray(radius, float)
    none = np.zeros(0, np.int64)
    if len(points) == 0 or len(centres) == 0:
        return none, none
    dim = points.shape[1]
    lo, hi = centres - radius[:, None], centres + radius[:, None]
    origin = lo.min(axis=0)
    extent = np.maximum(hi.max(axis=0) - origin, 1e-300)
    # buckets as wide as the largest ball, at most ~ 8 per ball
    size = max(2.0 * float(radius.max()), (float(np.prod(extent)) / (8.0 * len(centres))) ** (1.0 / dim),
               1e-300)
    shape = np.floor(extent / size).astype(np.int64) + 1
    strides = np.ones(dim, np.int64)
    for k in range(dim - 2, -1, -1):
        strides[k] = strides[k + 1] * shape[k + 1]
    lo_idx = np.clip(np.floor((lo - origin) / size).astype(np.int64), 0, shape - 1)
    hi_idx = np.clip(np.floor((hi - origin) / size).astype(np.int64), 0, shape - 1)
    offsets, balls = bin_boxes(lo_idx, hi_idx, strides, int(np.prod(shape)))
    return _pairs(points, centres, radius, origin, size, shape, strides, offsets, balls)
