"""The steps that the bucket-grid searches of fdfem.ib share (numba): the buckets a box
overlaps, walking them, a bucket's number, result pairs in arrays that grow, and the
boxes binned into buckets.  The grids themselves are
``fdfem.ib.cell_index`` (cell centroids), ``fdfem.ib.point_location`` (cell boxes) and
``fdfem.ib.proximity`` (points).  No dolfinx.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["bin_boxes", "box_buckets", "bucket_id", "point_bucket", "next_bucket", "pushed"]


@numba.njit(cache=True, inline="always")
def box_buckets(lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, size: np.ndarray,
                shape: np.ndarray, first: np.ndarray, last: np.ndarray) -> bool:
    """The buckets ``first`` .. ``last`` (per axis, clamped to the grid of ``shape``
    buckets of ``size`` from ``origin``) that the box lo..hi overlaps; False if it
    misses the grid."""
    for k in range(len(lo)):
        a = int(np.floor((lo[k] - origin[k]) / size[k]))
        b = int(np.floor((hi[k] - origin[k]) / size[k]))
        if b < 0 or a >= shape[k]:
            return False
        first[k] = max(a, 0)
        last[k] = min(b, shape[k] - 1)
    return True


@numba.njit(cache=True, inline="always")
def bucket_id(idx: np.ndarray, strides: np.ndarray) -> int:
    """The number of the bucket with index ``idx`` (the last axis fastest)."""
    b = 0
    for k in range(len(idx)):
        b += idx[k] * strides[k]
    return b


@numba.njit(cache=True, inline="always")
def point_bucket(points: np.ndarray, p: int, origin: np.ndarray, size: float,
                 shape: np.ndarray, strides: np.ndarray) -> int:
    """The number of the bucket (of width ``size``) that holds point p, -1 outside the grid."""
    b = 0
    for k in range(points.shape[1]):
        i = int(np.floor((points[p, k] - origin[k]) / size))
        if i < 0 or i >= shape[k]:
            return -1
        b += i * strides[k]
    return b


@numba.njit(cache=True, inline="always")
def next_bucket(idx: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Step the bucket index ``idx`` to the next bucket of the box lo..hi (inclusive,
    the last axis fastest); False when it has passed the last one."""
    k = len(idx) - 1
    while k >= 0:
        idx[k] += 1
        if idx[k] <= hi[k]:
            return True
        idx[k] = lo[k]
        k -= 1
    return False


@numba.njit(cache=True, inline="always")
def pushed(first: np.ndarray, second: np.ndarray, count: int, x: int,
           y: int) -> tuple[np.ndarray, np.ndarray, int]:
    """(first, second, count + 1) with the pair (x, y) as entry ``count`` (the arrays
    doubled when full)."""
    if count == len(first):
        first = np.concatenate((first, np.empty(len(first), first.dtype)))
        second = np.concatenate((second, np.empty(len(second), second.dtype)))
    first[count] = x
    second[count] = y
    return first, second, count + 1


@numba.njit(cache=True)
def bin_boxes(lo_idx: np.ndarray, hi_idx: np.ndarray, strides: np.ndarray,
               num_buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR (offsets, entries) of the boxes (cells, balls) in each bucket: box i covers the
    buckets lo_idx[i] .. hi_idx[i] (per axis)."""
    ncells, dim = lo_idx.shape
    counts = np.zeros(num_buckets + 1, np.int64)      # then the offsets
    idx = np.zeros(dim, np.int64)
    for pass_ in range(2):
        if pass_ == 1:
            for b in range(num_buckets):
                counts[b + 1] += counts[b]
            cells = np.empty(counts[num_buckets], np.int64)
            fill = counts[:num_buckets].copy()
        for c in range(ncells):
            for k in range(dim):
                idx[k] = lo_idx[c, k]
            while True:
                b = bucket_id(idx, strides)
                if pass_ == 0:
                    counts[b + 1] += 1
                else:
                    cells[fill[b]] = c
                    fill[b] += 1
                if not next_bucket(idx, lo_idx[c], hi_idx[c]):
                    break
    return counts, cells
