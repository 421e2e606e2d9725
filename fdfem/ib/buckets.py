"""The steps that the bucket-grid searches of fdfem.ib share (numba): the buckets a box
overlaps, walking them, a bucket's number, and result pairs in arrays that grow.  The grids themselves are
``fdfem.ib.cell_index`` (cell centroids), ``fdfem.ib.point_location`` (cell boxes) and
``fdfem.ib.proximity`` (points).  No dolfinx.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["box_buckets", "bucket_id", "next_bucket", "pushed"]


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
