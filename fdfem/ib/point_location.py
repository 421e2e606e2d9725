"""Which local cell holds each point, and a P1/P2 field's value there: the probes of
eqs (3) and (4).

The forcing evaluates the fluid velocity at two probes per interface node outside
the body, some 5700 points per step with 50 disks.  dolfinx's bounding-box tree
(``compute_collisions`` + ``compute_colliding_cells``) located them in 6 of the 16 ms
that u_ib took per step (issue 8), ``Function.eval`` took 2 more.  Here the cells'
bounding boxes are binned once into a uniform grid of buckets (about one cell per
bucket), and a point is tested against the cells of its bucket only, with its
barycentric coordinates (the inverse affine maps are computed once): one numba loop
over the points; a P1 or P2 Lagrange field is then summed from its basis in those
coordinates (:class:`LagrangeProbe`).

A point is in a cell when each of its barycentric coordinates is >= -``tolerance``
(1e-12: above the round-off of the affine pull-back, so that a point on a shared edge
is in both cells; dolfinx 0.5.2 does not find a point even 1e-13 outside the mesh
either, its boxes are not padded); of several cells (a point on a shared edge or
vertex) the first of its bucket is returned: a continuous field has the same value in
each, up to round-off.  Simplices only (affine cells).  No dolfinx.
"""
from __future__ import annotations

import numba
import numpy as np

from fdfem.ib.buckets import bin_boxes, point_bucket

__all__ = ["CellLocator", "LagrangeProbe", "lagrange_nodes", "lagrange_basis", "is_lagrange_layout"]


@numba.njit(cache=True, inline="always")
def _barycentric(points: np.ndarray, p: int, v0: np.ndarray, inv: np.ndarray, c: int,
                 lam: np.ndarray) -> None:
    """Barycentric coordinates (dim + 1) of point p in cell c: xi = J^-1 (x - v0),
    lambda = (1 - sum xi, xi); written out for 2 and 3 dimensions."""
    if points.shape[1] == 2:
        dx, dy = points[p, 0] - v0[c, 0], points[p, 1] - v0[c, 1]
        lam[1] = inv[c, 0, 0] * dx + inv[c, 0, 1] * dy
        lam[2] = inv[c, 1, 0] * dx + inv[c, 1, 1] * dy
        lam[0] = 1.0 - lam[1] - lam[2]
    else:
        dx, dy, dz = points[p, 0] - v0[c, 0], points[p, 1] - v0[c, 1], points[p, 2] - v0[c, 2]
        lam[1] = inv[c, 0, 0] * dx + inv[c, 0, 1] * dy + inv[c, 0, 2] * dz
        lam[2] = inv[c, 1, 0] * dx + inv[c, 1, 1] * dy + inv[c, 1, 2] * dz
        lam[3] = inv[c, 2, 0] * dx + inv[c, 2, 1] * dy + inv[c, 2, 2] * dz
        lam[0] = 1.0 - lam[1] - lam[2] - lam[3]


@numba.njit(cache=True, inline="always")
def _smallest_barycentric(points: np.ndarray, p: int, v0: np.ndarray, inv: np.ndarray,
                          c: int) -> float:
    """min_i lambda_i of point p in cell c (in registers: :func:`_barycentric` through
    an array took 4 times as long in the location loop)."""
    if points.shape[1] == 2:
        dx, dy = points[p, 0] - v0[c, 0], points[p, 1] - v0[c, 1]
        l1 = inv[c, 0, 0] * dx + inv[c, 0, 1] * dy
        l2 = inv[c, 1, 0] * dx + inv[c, 1, 1] * dy
        return min(1.0 - l1 - l2, l1, l2)
    dx, dy, dz = points[p, 0] - v0[c, 0], points[p, 1] - v0[c, 1], points[p, 2] - v0[c, 2]
    l1 = inv[c, 0, 0] * dx + inv[c, 0, 1] * dy + inv[c, 0, 2] * dz
    l2 = inv[c, 1, 0] * dx + inv[c, 1, 1] * dy + inv[c, 1, 2] * dz
    l3 = inv[c, 2, 0] * dx + inv[c, 2, 1] * dy + inv[c, 2, 2] * dz
    return min(1.0 - l1 - l2 - l3, l1, l2, l3)


@numba.njit(cache=True, inline="always")
def _cell_of(points: np.ndarray, p: int, origin: np.ndarray, size: float, shape: np.ndarray,
             strides: np.ndarray, offsets: np.ndarray, bucket_cells: np.ndarray,
             v0: np.ndarray, inv: np.ndarray, tolerance: float) -> int:
    """The first cell of point p's bucket that contains it, or -1."""
    b = point_bucket(points, p, origin, size, shape, strides)
    if b >= 0:
        for j in range(offsets[b], offsets[b + 1]):
            c = bucket_cells[j]
            if _smallest_barycentric(points, p, v0, inv, c) >= -tolerance:
                return c
    return -1


@numba.njit(cache=True)
def _locate(points: np.ndarray, origin: np.ndarray, size: float, shape: np.ndarray,
            strides: np.ndarray, offsets: np.ndarray, bucket_cells: np.ndarray,
            v0: np.ndarray, inv: np.ndarray, tolerance: float) -> np.ndarray:
    """For each point the first cell of its bucket that contains it, or -1."""
    out = np.empty(len(points), np.int32)
    for p in range(len(points)):
        out[p] = _cell_of(points, p, origin, size, shape, strides, offsets, bucket_cells,
                          v0, inv, tolerance)
    return out


class CellLocator:
    """Point location in a fixed set of simplex cells (the owned cells of a rank)."""

    def __init__(self, vertices: np.ndarray, tolerance: float = 1e-12) -> None:
        """``vertices`` (ncells, dim + 1, dim): the cells' vertex coordinates."""
        verts = np.asarray(vertices, float)
        self.num_cells, nv, self.dim = verts.shape
        dim = self.dim
        self.tolerance = float(tolerance)
        self.v0 = np.ascontiguousarray(verts[:, 0, :])
        jac = np.transpose(verts[:, 1:, :] - verts[:, :1, :], (0, 2, 1))     # columns: edges
        self.inv = np.ascontiguousarray(np.linalg.inv(jac)) if self.num_cells else np.zeros((0, dim, dim))
        lo = verts.min(axis=1) if self.num_cells else np.zeros((0, dim))
        hi = verts.max(axis=1) if self.num_cells else np.zeros((0, dim))
        pad = 1e-9 * (np.max(hi - lo) if self.num_cells else 1.0)
        lo, hi = lo - pad, hi + pad
        self.origin = lo.min(axis=0) if self.num_cells else np.zeros(dim)
        extent = (hi.max(axis=0) - self.origin) if self.num_cells else np.ones(dim)
        # about one cell per bucket: the mean box edge
        self.size = float(np.mean(hi - lo)) if self.num_cells else 1.0
        self.shape = np.maximum(np.ceil(extent / self.size).astype(np.int64), 1)
        self.strides = np.ones(dim, np.int64)
        for k in range(dim - 2, -1, -1):
            self.strides[k] = self.strides[k + 1] * self.shape[k + 1]
        lo_idx = np.clip(np.floor((lo - self.origin) / self.size).astype(np.int64), 0, self.shape - 1)
        hi_idx = np.clip(np.floor((hi - self.origin) / self.size).astype(np.int64), 0, self.shape - 1)
        self.offsets, self.cells = bin_boxes(lo_idx, hi_idx, self.strides, int(np.prod(self.shape)))

    def locate(self, points: np.ndarray) -> np.ndarray:
        """(n,) int32: a cell containing each point (n, >= dim), -1 where none does."""
        if len(points) == 0 or self.num_cells == 0:
            return np.full(len(points), -1, np.int32)
        pts = np.ascontiguousarray(np.asarray(points, float).reshape(len(points), -1)[:, :self.dim])
        return _locate(pts, self.origin, self.size, self.shape, self.strides, self.offsets,
                       self.cells, self.v0, self.inv, self.tolerance)


# the edges of the reference simplex in the order of their dofs (basix/DOLFINx numbering)
_EDGES = {2: ((1, 2), (0, 2), (0, 1)), 3: ((2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1))}


def lagrange_nodes(vertices: np.ndarray, degree: int) -> np.ndarray | None:
    """The nodes (ncells, ndofs, dim) of the P1 or P2 Lagrange element on simplex cells
    (vertices (ncells, dim + 1, dim)), in the element's dof order: the vertices, then the
    edge midpoints; None for other degrees."""
    verts = np.asarray(vertices, float)
    if degree == 1:
        return verts
    if degree == 2 and verts.shape[2] in _EDGES:
        mids = [0.5 * (verts[:, a] + verts[:, b]) for a, b in _EDGES[verts.shape[2]]]
        return np.concatenate([verts, np.stack(mids, axis=1)], axis=1)
    return None


def lagrange_basis(bary: np.ndarray, degree: int) -> np.ndarray:
    """The P1 or P2 basis (n, ndofs) at points of barycentric coordinates (n, dim + 1),
    in the element's dof order: l_i (P1); l_i (2 l_i - 1), then 4 l_a l_b on the edges (P2)."""
    lam = np.asarray(bary, float)
    if degree == 1:
        return lam.copy()
    edges = _EDGES[lam.shape[1] - 1]
    return np.column_stack([lam * (2.0 * lam - 1.0)] + [4.0 * lam[:, a] * lam[:, b] for a, b in edges])


def is_lagrange_layout(vertices: np.ndarray, cell_nodes: np.ndarray, node_x: np.ndarray,
                       degree: int) -> bool:
    """Are the nodes ``node_x`` (nnodes, >= dim) that the cells reference through
    ``cell_nodes`` (>= ncells, ndofs) the P1/P2 nodes of the cells ``vertices``
    (ncells, dim + 1, dim), in :func:`lagrange_nodes`' order?"""
    verts = np.asarray(vertices, float)
    nodes = lagrange_nodes(verts, degree)
    cell_nodes = np.asarray(cell_nodes)[:len(verts)]
    if nodes is None or nodes.shape[:2] != cell_nodes.shape:
        return False
    if not nodes.size:
        return True
    scale = float(np.max(np.abs(nodes)))
    x = np.asarray(node_x)[:, :verts.shape[2]]
    return bool(np.max(np.abs(x[cell_nodes] - nodes)) <= 1e-10 * scale)


@numba.njit(cache=True, inline="always")
def _value_at(points: np.ndarray, p: int, c: int, v0: np.ndarray, inv: np.ndarray,
              cell_nodes: np.ndarray, values: np.ndarray, edges: np.ndarray, lam: np.ndarray,
              out: np.ndarray) -> None:
    """out[p] = sum_k phi_k(x_p) u_k on cell c, for a P1 (no ``edges``) or P2 field, the
    basis in barycentric coordinates l: l_i (P1); l_i (2 l_i - 1) at the vertices and
    4 l_a l_b at the edge (a, b) (P2); ``lam``: scratch (dim + 1)."""
    dim, bs = points.shape[1], values.shape[1]
    _barycentric(points, p, v0, inv, c, lam)
    for j in range(bs):
        out[p, j] = 0.0
    for i in range(dim + 1):
        phi = lam[i] * (2.0 * lam[i] - 1.0) if len(edges) else lam[i]
        node = cell_nodes[c, i]
        for j in range(bs):
            out[p, j] += phi * values[node, j]
    for e in range(len(edges)):
        phi = 4.0 * lam[edges[e, 0]] * lam[edges[e, 1]]
        node = cell_nodes[c, dim + 1 + e]
        for j in range(bs):
            out[p, j] += phi * values[node, j]


@numba.njit(cache=True)
def _evaluate(points: np.ndarray, cells: np.ndarray, v0: np.ndarray, inv: np.ndarray,
              cell_nodes: np.ndarray, values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The field at points in given cells (:func:`_value_at`)."""
    out = np.empty((len(points), values.shape[1]))
    lam = np.empty(points.shape[1] + 1)
    for p in range(len(points)):
        _value_at(points, p, cells[p], v0, inv, cell_nodes, values, edges, lam, out)
    return out


@numba.njit(cache=True)
def _locate_evaluate(points: np.ndarray, origin: np.ndarray, size: float, shape: np.ndarray,
                     strides: np.ndarray, offsets: np.ndarray, bucket_cells: np.ndarray,
                     v0: np.ndarray, inv: np.ndarray, tolerance: float, cell_nodes: np.ndarray,
                     values: np.ndarray, edges: np.ndarray,
                     guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cell of each point (-1: none) and the field there (0 where none), in one pass
    over the points: the cell's map is read once, while it is in the cache.  A point's
    ``guess`` (a cell, -1: none; an empty array: no guesses) is tried first."""
    cells = np.empty(len(points), np.int32)
    out = np.zeros((len(points), values.shape[1]))
    lam = np.empty(points.shape[1] + 1)
    guessed = len(guess) == len(points)
    for p in range(len(points)):
        c = guess[p] if guessed else -1
        if c < 0 or _smallest_barycentric(points, p, v0, inv, c) < -tolerance:
            c = _cell_of(points, p, origin, size, shape, strides, offsets, bucket_cells, v0,
                         inv, tolerance)
        cells[p] = c
        if c >= 0:
            _value_at(points, p, c, v0, inv, cell_nodes, values, edges, lam, out)
    return out, cells


_NO_GUESS = np.zeros(0, np.int32)


class LagrangeProbe:
    """Values of a P1 or P2 Lagrange field at located points (:class:`CellLocator`),
    without dolfinx: the probes of eqs (3)-(4) took 2 ms per step in ``Function.eval``
    with 50 disks.  Built only when the space's node coordinates are the Lagrange nodes
    of the affine cells in the expected order (checked: :meth:`build` returns None
    otherwise, and the caller evaluates with dolfinx)."""

    def __init__(self, locator: CellLocator, cell_nodes: np.ndarray, degree: int) -> None:
        self.locator = locator
        self.cell_nodes = np.ascontiguousarray(cell_nodes, np.int64)
        dim = locator.dim
        self.edges = (np.array(_EDGES[dim], np.int64) if degree == 2
                      else np.zeros((0, 2), np.int64))

    @classmethod
    def build(cls, locator: CellLocator, vertices: np.ndarray, cell_nodes: np.ndarray,
              node_x: np.ndarray, degree: int) -> "LagrangeProbe | None":
        """A probe for the field whose nodes ``node_x`` (nnodes, dim) the cells (vertices
        (ncells, dim + 1, dim), the locator's) reference through ``cell_nodes``
        (ncells, ndofs), or None if they are not the P1/P2 nodes of those cells."""
        if not is_lagrange_layout(vertices, cell_nodes, node_x, degree):
            return None
        return cls(locator, np.asarray(cell_nodes)[:len(vertices)], degree)

    def locate_values(self, values: np.ndarray, points: np.ndarray,
                      guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(field (n, bs), cells (n,)): :meth:`CellLocator.locate` and :meth:`values` in
        one pass; the field is 0 at points that no cell holds (cell -1).  ``guess``
        (n,): a cell to try first for each point (-1: none), e.g. last step's."""
        L = self.locator
        if len(points) == 0 or L.num_cells == 0:
            return np.zeros((len(points), np.shape(values)[1])), np.full(len(points), -1, np.int32)
        pts = np.ascontiguousarray(np.asarray(points, float).reshape(len(points), -1)[:, :L.dim])
        return _locate_evaluate(pts, L.origin, L.size, L.shape, L.strides, L.offsets, L.cells,
                                L.v0, L.inv, L.tolerance, self.cell_nodes,
                                np.ascontiguousarray(values, float), self.edges,
                                _NO_GUESS if guess is None else
                                np.ascontiguousarray(guess, np.int32))

    def values(self, values: np.ndarray, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """(n, bs): the field with node values ``values`` (nnodes, bs) at ``points``
        (n, >= dim) in ``cells`` (n,), which contain them."""
        dim = self.locator.dim
        if len(points) == 0:
            return np.zeros((0, np.shape(values)[1]))
        pts = np.ascontiguousarray(np.asarray(points, float).reshape(len(points), -1)[:, :dim])
        return _evaluate(pts, np.asarray(cells, np.int64), self.locator.v0, self.locator.inv,
                         self.cell_nodes, np.ascontiguousarray(values, float), self.edges)
