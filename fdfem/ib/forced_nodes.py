"""The velocity nodes each body forces: those of its internal cells, and those of its
interface cells that are not among them (``ImmersedForcing.update``, eqs 3-5), and
their values set body by body.

Per body, sorted by node.  With keys body * num_nodes + node this was two ``np.unique``
and an ``np.isin`` over all bodies' cell nodes (1 of the 11 ms that u_ib took per step
with 50 disks, issue 8); here one numba pass over the cells marks the nodes of each
body in a stamp array and sorts each body's few nodes.  The result is the same.  No
dolfinx.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["body_nodes", "set_rows_in_order"]


@numba.njit(cache=True)
def _body_nodes(internal: np.ndarray, owner_int: np.ndarray, interface: np.ndarray,
                owner_if: np.ndarray, cell_nodes: np.ndarray, num_nodes: int,
                num_bodies: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    npc = cell_nodes.shape[1]
    stamp_int = np.full(num_nodes, -1, np.int64)
    stamp_if = np.full(num_nodes, -1, np.int64)
    n_int = np.empty(len(internal) * npc, np.int64)
    b_int = np.empty(len(internal) * npc, np.int64)
    n_if = np.empty(len(interface) * npc, np.int64)
    b_if = np.empty(len(interface) * npc, np.int64)
    i = j = count_int = count_if = 0
    for b in range(num_bodies):
        start = count_int
        while i < len(internal) and owner_int[i] == b:
            for k in range(npc):
                node = cell_nodes[internal[i], k]
                if stamp_int[node] != b:
                    stamp_int[node] = b
                    n_int[count_int] = node
                    b_int[count_int] = b
                    count_int += 1
            i += 1
        n_int[start:count_int] = np.sort(n_int[start:count_int])
        start = count_if
        while j < len(interface) and owner_if[j] == b:
            for k in range(npc):
                node = cell_nodes[interface[j], k]
                if stamp_int[node] != b and stamp_if[node] != b:
                    stamp_if[node] = b
                    n_if[count_if] = node
                    b_if[count_if] = b
                    count_if += 1
            j += 1
        n_if[start:count_if] = np.sort(n_if[start:count_if])
    return b_int[:count_int], n_int[:count_int], b_if[:count_if], n_if[:count_if]


def body_nodes(internal: np.ndarray, owner_int: np.ndarray, interface: np.ndarray,
               owner_if: np.ndarray, cell_nodes: np.ndarray, num_nodes: int,
               num_bodies: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(b_int, n_int, b_if, n_if): body and node of every node of each body's internal
    cells, then of its interface cells that are not internal nodes of the same body;
    sorted by body, then node.  The cell lists are body by body (``owner_*``
    non-decreasing, as ``fdfem.ib.colour.AllBodyCells``)."""
    for owner in (owner_int, owner_if):
        if len(owner) > 1 and np.any(np.diff(owner) < 0):
            raise ValueError("body_nodes: the cells must be listed body by body")
    return _body_nodes(np.asarray(internal, np.int64), np.asarray(owner_int, np.int64),
                       np.asarray(interface, np.int64), np.asarray(owner_if, np.int64),
                       np.ascontiguousarray(cell_nodes, np.int64), int(num_nodes),
                       int(num_bodies))


@numba.njit(cache=True)
def _set_rows(dst: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    for i in range(len(rows)):
        for j in range(values.shape[1]):
            dst[rows[i], j] = values[i, j]


def set_rows_in_order(dst: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """dst[rows[i], :k] = values[i] for i in order (values (m, k) or (m,), broadcast to
    k = 1): a node listed for several bodies keeps the last body's value, which numpy's
    fancy assignment does not promise (and ``np.unique`` to find the last of each took
    longer than this loop)."""
    values = np.asarray(values, float)
    if values.ndim == 1:
        values = values[:, None]
    if dst.ndim != 2 or not dst.flags["C_CONTIGUOUS"]:
        raise ValueError("set_rows_in_order: dst must be a C-contiguous 2D array")
    _set_rows(dst, np.asarray(rows, np.int64), np.ascontiguousarray(values))
