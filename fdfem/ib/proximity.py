"""Which points lie within a radius of which body centre (numba, a bucket grid).

The forcing asks, for the probe points of eqs (3)-(4), which of them are inside or next
to a body other than their own (``ImmersedForcing._outside_bodies``): the pairs
(point, body) with |x - c_b| <= r_b, before the shapes' signed distance is evaluated
on those pairs only.  A k-d tree of the points built every step cost 1.5 of the 16 ms
that u_ib took with 50 disks (issue 8); here the points are binned once per call into
a uniform grid of buckets as wide as the largest radius, and each body visits the
buckets its ball overlaps.  No dolfinx.
"""
from __future__ import annotations

import numba
import numpy as np

from fdfem.ib.buckets import box_buckets, bucket_id, next_bucket, pushed

__all__ = ["points_within"]


@numba.njit(cache=True)
def _pairs(points: np.ndarray, centres: np.ndarray, radius: np.ndarray, origin: np.ndarray,
           size: float, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n, dim = points.shape
    # bucket of every point (the last axis fastest), then the points bucket by bucket
    strides = np.ones(dim, np.int64)
    for k in range(dim - 2, -1, -1):
        strides[k] = strides[k + 1] * shape[k + 1]
    nb = strides[0] * shape[0]
    bucket = np.empty(n, np.int64)
    for p in range(n):
        b = 0
        for k in range(dim):
            i = int((points[p, k] - origin[k]) / size)
            b += min(max(i, 0), shape[k] - 1) * strides[k]
        bucket[p] = b
    offsets = np.zeros(nb + 1, np.int64)
    for p in range(n):
        offsets[bucket[p] + 1] += 1
    for b in range(nb):
        offsets[b + 1] += offsets[b]
    order = np.empty(n, np.int64)          # the points bucket by bucket (a counting sort)
    fill = offsets[:nb].copy()
    for p in range(n):
        order[fill[bucket[p]]] = p
        fill[bucket[p]] += 1
    lo = np.empty(dim, np.int64)
    hi = np.empty(dim, np.int64)
    idx = np.empty(dim, np.int64)
    found_p = np.empty(16, np.int64)
    found_b = np.empty(16, np.int64)
    count = 0
    sizes = np.full(dim, size)
    for body in range(centres.shape[0]):
        if not box_buckets(centres[body] - radius[body], centres[body] + radius[body], origin,
                           sizes, shape, lo, hi):
            continue
        idx[:] = lo
        while True:
            b = bucket_id(idx, strides)
            for j in range(offsets[b], offsets[b + 1]):
                p = order[j]
                s = 0.0
                for k in range(dim):
                    d = points[p, k] - centres[body, k]
                    s += d * d
                if np.sqrt(s) <= radius[body]:
                    found_p, found_b, count = pushed(found_p, found_b, count, p, body)
            if not next_bucket(idx, lo, hi):
                break
    return found_p[:count], found_b[:count]


def points_within(points: np.ndarray, centres: np.ndarray,
                  radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(point, body): every pair with |points[p] - centres[b]| <= radius[b] (points
    (n, dim), centres (N, dim), radius (N,)), body by body."""
    points = np.ascontiguousarray(points, float)
    centres = np.ascontiguousarray(centres, float)
    radius = np.ascontiguousarray(radius, float)
    none = np.zeros(0, np.int64)
    if len(points) == 0 or len(centres) == 0:
        return none, none
    lo = points.min(axis=0)
    extent = points.max(axis=0) - lo
    # buckets as wide as the largest ball, but not more buckets than points
    volume = float(np.prod(np.maximum(extent, 1e-12 * max(float(extent.max()), 1e-300))))
    size = max(float(radius.max()), (volume / len(points)) ** (1.0 / points.shape[1]), 1e-300)
    shape = np.floor(extent / size).astype(np.int64) + 1
    return _pairs(points, centres, radius, lo, size, shape)
