"""A bucket grid of cell centroids: which local cells can meet a body's bounding box.

Built once per mesh by :class:`fdfem.ib.colour.ColourField`, queried per body and step,
so that the colour function only visits the cells near each body."""
from __future__ import annotations

import numba
import numpy as np

from fdfem.ib.buckets import box_buckets, bucket_id, next_bucket, pushed

__all__ = ["CellIndex"]


class CellIndex:
    """Uniform bucket grid of cell centroids, for "cells whose bounding sphere meets
    this box" queries that only touch buckets overlapping the box."""

    def __init__(self, centroids: np.ndarray, radii: np.ndarray) -> None:
        self.centroids, self.radii = centroids, radii
        n, dim = centroids.shape
        self.dim = dim
        self.r_max = float(radii.max()) if n else 0.0
        lo = centroids.min(axis=0) if n else np.zeros(dim)
        hi = centroids.max(axis=0) if n else np.ones(dim)
        ext = np.maximum(hi - lo, 1e-12 * max(float(np.max(hi - lo)), 1.0))
        size = (float(np.prod(ext)) / max(n, 1)) ** (1.0 / dim) * 2.0   # ~2^d cells a bucket
        self.nb = np.maximum(1, np.ceil(ext / size)).astype(np.int64)
        self.origin, self.size = lo, ext / self.nb
        ids = self._ids(np.clip(np.floor((centroids - lo) / self.size).astype(np.int64), 0,
                                self.nb - 1))
        self.order = np.argsort(ids, kind="stable").astype(np.int64)
        self.offsets = np.zeros(int(np.prod(self.nb)) + 1, dtype=np.int64)
        np.cumsum(np.bincount(ids, minlength=int(np.prod(self.nb))), out=self.offsets[1:])

    def _ids(self, ijk: np.ndarray) -> np.ndarray:
        ids = ijk[..., 0]
        for k in range(1, self.dim):
            ids = ids * self.nb[k] + ijk[..., k]     # the last axis varies fastest
        return ids

    def query(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Local cells whose centroid lies within its circumradius of the box [lo, hi]."""
        if len(self.centroids) == 0:
            return np.zeros(0, dtype=np.int64)
        a = np.floor((lo - self.r_max - self.origin) / self.size).astype(np.int64)
        b = np.floor((hi + self.r_max - self.origin) / self.size).astype(np.int64)
        if np.any(b < 0) or np.any(a >= self.nb):
            return np.zeros(0, dtype=np.int64)
        a, b = np.clip(a, 0, self.nb - 1), np.clip(b, 0, self.nb - 1)
        import itertools
        # fixing all but the last axis leaves a contiguous run of buckets
        rows = itertools.product(*[range(a[k], b[k] + 1) for k in range(self.dim - 1)])
        parts = []
        for row in rows:
            first = self._ids(np.array(list(row) + [a[-1]]))
            last = self._ids(np.array(list(row) + [b[-1]]))
            parts.append(self.order[self.offsets[first]:self.offsets[last + 1]])
        cells = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        c = self.centroids[cells]
        gap = np.linalg.norm(c - np.clip(c, lo, hi), axis=1)
        return cells[gap <= self.radii[cells]]

    def query_many(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`query` of N boxes (N, dim) at once: (cells, box), the cells of box 0,
        then of box 1, ..., each in the order ``query`` gives them (one numba loop over
        the boxes' buckets: the colour function asks every step for all bodies)."""
        lo = np.ascontiguousarray(np.atleast_2d(lo), float)
        hi = np.ascontiguousarray(np.atleast_2d(hi), float)
        none = np.zeros(0, dtype=np.int64)
        if len(self.centroids) == 0 or len(lo) == 0:
            return none, none
        return _query_boxes(lo, hi, self.r_max, np.asarray(self.origin, float),
                            np.asarray(self.size, float), self.nb, self.offsets, self.order,
                            np.ascontiguousarray(self.centroids, float),
                            np.ascontiguousarray(self.radii, float))


@numba.njit(cache=True)
def _query_boxes(lo: np.ndarray, hi: np.ndarray, r_max: float, origin: np.ndarray,
                 size: np.ndarray, nb: np.ndarray, offsets: np.ndarray, order: np.ndarray,
                 centroids: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cells of each box [lo, hi] whose centroid lies within its circumradius of the
    box, box by box, the buckets in index order (the last axis fastest) and the cells
    of a bucket in ``order``: the order of :meth:`CellIndex.query`."""
    n, dim = lo.shape
    strides = np.ones(dim, np.int64)
    for k in range(dim - 2, -1, -1):
        strides[k] = strides[k + 1] * nb[k + 1]
    a = np.empty(dim, np.int64)
    b = np.empty(dim, np.int64)
    idx = np.empty(dim, np.int64)
    cells = np.empty(1024, np.int64)
    boxes = np.empty(1024, np.int64)
    count = 0
    for q in range(n):
        if not box_buckets(lo[q] - r_max, hi[q] + r_max, origin, size, nb, a, b):
            continue
        idx[:] = a
        while True:
            bucket = bucket_id(idx, strides)
            for j in range(offsets[bucket], offsets[bucket + 1]):
                c = order[j]
                s = 0.0
                for k in range(dim):
                    d = centroids[c, k] - min(max(centroids[c, k], lo[q, k]), hi[q, k])
                    s += d * d
                if np.sqrt(s) <= radii[c]:
                    cells, boxes, count = pushed(cells, boxes, count, c, q)
            if not next_bucket(idx, a, b):
                break
    return cells[:count], boxes[:count]
