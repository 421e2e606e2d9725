"""Eq. (7)'s per-cell integrals on the forcing cells only (numba).

The hydrodynamic force of eq. (7) needs, on each forcing cell K of each body,

    int_K s,  int_K x x s,  int_K u,  int_K x x u,    s = gamma/dt chi (beta u - beta u_t)

(``ImmersedForcing.hydrodynamic_force_arrays``; -s is the force density, the u moments give the
fluid's momentum inside the body), and the pressure-force change of the projection
scheme int_K chi beta grad(p) and its moment (``fdfem.ib.pressure_increment``).
Assembled as DG0-tested forms they visit every cell of the mesh: 3.0 and 1.6 ms per step
with 50 disks, whose 3000 forcing cells are a fifth of the 14784.  Here the integrands
are evaluated at the points of a quadrature rule exact for their degree (basix's, the
rule dolfinx uses) on the forcing cells alone, with the P1/P2 basis in barycentric
coordinates (``fdfem.ib.point_location``): the same integrals up to round-off
(``tests/test_force_moments.py`` compares them with the assembled forms).  Built for P1
or P2 velocities and a P1 pressure on affine simplices; for other spaces
:meth:`ForceMoments.build` returns None and the forms are assembled.
"""
from __future__ import annotations

import basix
import numba
import numpy as np

from fdfem.ib.point_location import is_lagrange_layout, lagrange_basis

__all__ = ["ForceMoments"]

_CELL = {2: basix.CellType.triangle, 3: basix.CellType.tetrahedron}


@numba.njit(cache=True, inline="always")
def _linear(values: np.ndarray, cell_nodes: np.ndarray, c: int, a: int, mass: np.ndarray,
            first: np.ndarray, v0: np.ndarray, jac: np.ndarray, det: np.ndarray,
            out0: np.ndarray, out1: np.ndarray, xi: np.ndarray) -> None:
    """int_K f and int_K x_i f (out0[a], out1[:, a]) on cell c of component a of a P1/P2
    field from its node values: f = sum_k f_k phi_k, x = v0 + J xi, with the reference
    integrals mass[k] = int phi_k and first[b, k] = int xi_b phi_k (``xi``: scratch of
    length dim; whole arrays and indices, not views: a view per call costs its
    reference counting)."""
    g = v0.shape[1]
    total = 0.0
    for b in range(g):
        xi[b] = 0.0
    for k in range(cell_nodes.shape[1]):
        f = values[cell_nodes[c, k], a]
        total += f * mass[k]
        for b in range(g):
            xi[b] += f * first[b, k]
    for i in range(g):               # int x_i f = v0_i int f + sum_b J_ib int xi_b f
        moment = v0[c, i] * total
        for b in range(g):
            moment += jac[c, i, b] * xi[b]
        out1[i, a] = det[c] * moment
    out0[a] = det[c] * total


@numba.njit(cache=True)
def _penalty_rows(cells: np.ndarray, v0: np.ndarray, jac: np.ndarray, det: np.ndarray,
                  cell_nodes: np.ndarray, chi: np.ndarray, weight: np.ndarray,
                  target: np.ndarray, u: np.ndarray, rate: float, qpoints: np.ndarray,
                  qweights: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Per cell: [int s (g), int x x s (1 or 3), int u (g), int x x u (1 or 3)] with
    s = rate chi (beta u - beta u_t), from the values at the quadrature points.

    The three components are summed side by side in scalars (in 2D the third repeats
    the second and is not used): one component after the other, or through small
    arrays, the kernel took three to five times as long."""
    m, g, nq, nd = len(cells), v0.shape[1], len(qweights), phi.shape[1]
    nrot = 1 if g == 2 else 3
    last = g - 1
    rows = np.zeros((m, 2 * (g + nrot)))
    x = np.zeros((nq, 3))
    f = np.empty((2, 3, nq))     # w s_a and w u_a at the points
    for i in range(m):
        c = cells[i]
        scale = rate * chi[c]
        for q in range(nq):
            for a in range(g):
                xa = v0[c, a]
                for b in range(g):
                    xa += jac[c, a, b] * qpoints[q, b]
                x[q, a] = xa
            b0 = b1 = b2 = t0 = t1 = t2 = u0 = u1 = u2 = 0.0
            for k in range(nd):
                node = cell_nodes[c, k]
                ph = phi[q, k]
                b0 += ph * weight[node, 0]
                b1 += ph * weight[node, 1]
                b2 += ph * weight[node, last]
                t0 += ph * target[node, 0]
                t1 += ph * target[node, 1]
                t2 += ph * target[node, last]
                u0 += ph * u[node, 0]
                u1 += ph * u[node, 1]
                u2 += ph * u[node, last]
            w = qweights[q] * det[c]
            f[0, 0, q] = w * scale * (b0 * u0 - t0)
            f[0, 1, q] = w * scale * (b1 * u1 - t1)
            f[0, 2, q] = w * scale * (b2 * u2 - t2)
            f[1, 0, q] = w * u0
            f[1, 1, q] = w * u1
            f[1, 2, q] = w * u2
        for j in range(2):          # s, then u
            at = j * (g + nrot)
            for a in range(g):
                total = 0.0
                for q in range(nq):
                    total += f[j, a, q]
                rows[i, at + a] = total
            for r in range(nrot):   # (x x f)_r = x_p f_q - x_q f_p
                p_, q_ = (0, 1) if g == 2 else ((r + 1) % 3, (r + 2) % 3)
                total = 0.0
                for q in range(nq):
                    total += x[q, p_] * f[j, q_, q] - x[q, q_] * f[j, p_, q]
                rows[i, at + g + r] = total
    return rows


@numba.njit(cache=True)
def _pressure_rows(cells: np.ndarray, v0: np.ndarray, jac: np.ndarray, inv: np.ndarray,
                   det: np.ndarray, cell_nodes: np.ndarray, p_nodes: np.ndarray,
                   chi: np.ndarray, weight: np.ndarray, p: np.ndarray, mass: np.ndarray,
                   first: np.ndarray) -> np.ndarray:
    """Per cell: [int chi beta grad p (g), its moment (1 or 3)] for a P1 pressure: grad p
    is constant on the cell, chi too, and beta is integrated with :func:`_linear`."""
    m, g = len(cells), v0.shape[1]
    nrot = 1 if g == 2 else 3
    rows = np.zeros((m, g + nrot))
    w0, w1 = np.empty(g), np.empty((g, g))
    grad, scratch = np.empty(g), np.empty(g)
    for i in range(m):
        c = cells[i]
        for a in range(g):
            # grad p = sum_k p_k grad lambda_k, grad lambda_{r+1} = row r of J^-1
            total = 0.0
            for r in range(g):
                total += (p[p_nodes[c, r + 1]] - p[p_nodes[c, 0]]) * inv[c, r, a]
            grad[a] = total * chi[c]
            _linear(weight, cell_nodes, c, a, mass, first, v0, jac, det, w0, w1, scratch)
            rows[i, a] = grad[a] * w0[a]
        for r in range(nrot):
            p_, q_ = (0, 1) if g == 2 else ((r + 1) % 3, (r + 2) % 3)
            rows[i, g + r] = grad[q_] * w1[p_, q_] - grad[p_] * w1[q_, p_]
    return rows


class ForceMoments:
    """The integrals of eq. (7) and of the pressure-force change on given owned cells,
    for the velocity space's nodes (``cell_nodes``, checked against the cells' Lagrange
    nodes by :meth:`build`)."""

    def __init__(self, vertices: np.ndarray, cell_nodes: np.ndarray, degree: int) -> None:
        verts = np.asarray(vertices, float)
        g = verts.shape[2]
        self.dim, self.vertices = g, verts
        self.v0 = np.ascontiguousarray(verts[:, 0, :])
        self.jac = np.ascontiguousarray(np.transpose(verts[:, 1:, :] - verts[:, :1, :], (0, 2, 1)))
        self.det = np.abs(np.linalg.det(self.jac)) if len(verts) else np.zeros(0)
        self.inv = np.ascontiguousarray(np.linalg.inv(self.jac)) if len(verts) else np.zeros((0, g, g))
        self.cell_nodes = np.ascontiguousarray(cell_nodes[:len(verts)], np.int64)
        # s: beta (deg k) u (k), its moment one more; exact for the pressure's too
        self.qpoints, self.qweights = (np.ascontiguousarray(a, float)
                                       for a in basix.make_quadrature(_CELL[g], 2 * degree + 1))
        bary = np.column_stack([1.0 - self.qpoints.sum(axis=1), self.qpoints])
        self.phi = np.ascontiguousarray(lagrange_basis(bary, degree))
        # int phi_k and int xi_b phi_k on the reference cell (exact: degree k + 1)
        self.mass = np.ascontiguousarray(self.qweights @ self.phi)
        self.first = np.ascontiguousarray((self.qpoints * self.qweights[:, None]).T @ self.phi)

    @classmethod
    def build(cls, vertices: np.ndarray, cell_nodes: np.ndarray, node_x: np.ndarray,
              degree: int) -> "ForceMoments | None":
        """For the owned cells ``vertices`` (ncells, dim + 1, dim) and a velocity space
        whose nodes ``node_x`` the cells reference through ``cell_nodes``; None if those
        are not the P1/P2 nodes of the cells (then the forms are assembled)."""
        verts = np.asarray(vertices, float)
        if not is_lagrange_layout(verts, cell_nodes, node_x, degree):
            return None
        return cls(verts, cell_nodes, degree)

    def penalty_rows(self, cells: np.ndarray, chi: np.ndarray, weight: np.ndarray,
                     target: np.ndarray, u: np.ndarray, rate: float) -> np.ndarray:
        """(m, 2 (g + nrot)) on ``cells``: int s, int x x s, int u, int x x u; ``chi`` per
        cell, the others (nnodes, bs) node values of beta, beta u_t and u; rate gamma/dt."""
        return _penalty_rows(np.asarray(cells, np.int64), self.v0, self.jac, self.det,
                             self.cell_nodes, np.ascontiguousarray(chi, float),
                             _nodal(weight), _nodal(target), _nodal(u), float(rate),
                             self.qpoints, self.qweights, self.phi)

    def pressure_rows(self, cells: np.ndarray, chi: np.ndarray, weight: np.ndarray,
                      p_nodes: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(m, g + nrot) on ``cells``: int chi beta grad p and its moment, for a P1
        pressure with node values ``p`` that the cells reference through ``p_nodes``
        (checked by the caller with ``is_lagrange_layout(self.vertices, ...)``)."""
        return _pressure_rows(np.asarray(cells, np.int64), self.v0, self.jac, self.inv,
                              self.det, self.cell_nodes, np.ascontiguousarray(p_nodes, np.int64),
                              np.ascontiguousarray(chi, float), _nodal(weight),
                              np.ascontiguousarray(p, float).reshape(-1), self.mass,
                              self.first)


def _nodal(values: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(values, float)
