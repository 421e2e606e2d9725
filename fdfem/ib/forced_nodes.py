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
def _collect(cells: np.ndarray, owner: np.ndarray, i: int, b: int, cell_nodes: np.ndarray,
             mark: np.ndarray, skip: np.ndarray, nodes: np.ndarray, bodies: np.ndarray,
             count: int) -> tuple[int, int]:
    """Append the nodes of body b's cells (from position i on) that neither ``mark`` nor
    ``skip`` stamps with b, stamp them in ``mark`` and sort them; the position after
    body b's cells and the new count."""
    start = count
    while i < len(cells) and owner[i] == b:
        for k in range(cell_nodes.shape[1]):
            node = cell_nodes[cells[i], k]
            if mark[node] != b and skip[node] != b:
                mark[node] = b
                nodes[count] = node
                bodies[count] = b
                count += 1
        i += 1
    nodes[start:count] = np.sort(nodes[start:count])
    return i, count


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
        i, count_int = _collect(internal, owner_int, i, b, cell_nodes, stamp_int, stamp_int,
                                n_int, b_int, count_int)
        j, count_if = _collect(interface, owner_if, j, b, cell_nodes, stamp_if, stamp_int,
                               n_if, b_if, count_if)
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
