"""The DEM sub-cycle split across MPI ranks by body index ranges, with ghost bodies.

Rank r owns the bodies lo_r..hi_r-1 (equal index ranges; a lattice population is
numbered layer by layer, so a range is a slab of the box).  It computes the pairs with
one of its bodies (a pair across two ranks on both, with the same numbers: the same
history on both) and the wall contacts of its bodies (their histories stay with it)
and integrates its own bodies only.  Per DEM step one small all-to-all exchange: the
owners send the states (x, v, w) of the *ghosts* (the other ranks' bodies in a rank's
pairs) with their rebuild flag.  When any rank's body has moved by half the skin,
every rank gathers all positions and rebuilds its lists (then the ghost lists are
exchanged anew).  At the end of a
sub-cycle every rank gathers every body's state: between sub-cycles all ranks hold the
same bodies, as the rest of fdfem expects.

Measured before this (DemSystem with every rank holding all bodies, the pairs split
and the partial loads summed by one Allreduce per step): the Allreduce of N x 6
doubles costs 0.55-2.7 ms per step at N = 8000 on this machine (CPU 0.3-0.75 ms), more
than the step itself (0.4 ms): slower than one rank.  The ghost layers of this scheme
are a few hundred bodies.
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["GhostExchange", "STATE_COLUMNS"]

# what a rank sends of a ghost each step: x, v, w
GHOST_COLUMNS = 9
# the body arrays gathered at the end of a sub-cycle (columns of each)
STATE_COLUMNS = (("position", 3), ("velocity", 3), ("quat", 4), ("angmom", 3), ("omega", 3),
                 ("force", 3), ("torque", 3))


class GhostExchange:
    """The ghost lists of one rank and the exchanges of a split sub-cycle (see module)."""

    def __init__(self, comm: Any, n: int) -> None:
        from mpi4py import MPI
        self.MPI = MPI
        self.comm = comm
        size = comm.size
        self.bounds = np.array([r * n // size for r in range(size + 1)], np.int64)
        self.lo, self.hi = int(self.bounds[comm.rank]), int(self.bounds[comm.rank + 1])
        self.ghosts = np.zeros(0, np.int64)                    # bodies of others in my pairs
        self.ghost_counts = np.zeros(size, np.int64)           # ... per owner rank
        self.sent = np.zeros(0, np.int64)                      # my bodies others hold as ghosts
        self.sent_counts = np.zeros(size, np.int64)            # ... per requesting rank
        self.rows = self.bounds[1:] - self.bounds[:-1]

    @property
    def own(self) -> np.ndarray:
        return np.array([self.lo, self.hi], np.int64)

    def set_ghosts(self, pair_i: np.ndarray, pair_j: np.ndarray) -> None:
        """New ghost lists from this rank's pairs; the owners learn what to send."""
        g = np.unique(np.concatenate([pair_i, pair_j]))
        g = g[(g < self.lo) | (g >= self.hi)]
        self.ghosts = g
        owner = np.searchsorted(self.bounds, g, side="right") - 1
        self.ghost_counts = np.bincount(owner, minlength=self.comm.size).astype(np.int64)
        wanted = self.comm.alltoall(np.split(g, np.cumsum(self.ghost_counts)[:-1]))
        self.sent = np.concatenate(wanted).astype(np.int64)
        self.sent_counts = np.array([len(w) for w in wanted], np.int64)

    def _alltoall(self, send: np.ndarray, send_counts: np.ndarray, recv_counts: np.ndarray,
                  width: int) -> np.ndarray:
        MPI = self.MPI
        sc, rc = send_counts * width, recv_counts * width
        recv = np.empty(int(rc.sum()))
        self.comm.Alltoallv([send, (sc, np.cumsum(sc) - sc), MPI.DOUBLE],
                            [recv, (rc, np.cumsum(rc) - rc), MPI.DOUBLE])
        return recv

    def ghost_states(self, pos: np.ndarray, vel: np.ndarray, omega: np.ndarray,
                     moved: bool) -> bool:
        """Send the states of my bodies that others hold as ghosts (and my rebuild flag
        to every rank), receive my ghosts'; True if any rank's flag is set."""
        s = self.sent
        body = np.hstack([pos[s], vel[s], omega[s]])
        flag = np.array([1.0 if moved else 0.0])
        parts, k = [], 0
        for c in self.sent_counts:          # to rank r: its ghosts of mine, then my flag
            parts += [body[k:k + c].ravel(), flag]
            k += c
        recv = self._alltoall(np.concatenate(parts), self.sent_counts * GHOST_COLUMNS + 1,
                              self.ghost_counts * GHOST_COLUMNS + 1, 1)
        last = np.cumsum(self.ghost_counts * GHOST_COLUMNS + 1) - 1   # each rank's flag
        data = np.delete(recv, last).reshape(-1, GHOST_COLUMNS)
        g = self.ghosts
        pos[g], vel[g], omega[g] = data[:, 0:3], data[:, 3:6], data[:, 6:9]
        return bool(moved or recv[last].any())

    def gather_positions(self, pos: np.ndarray) -> None:
        """Every body's position from its owner (before a rebuild)."""
        self._gather(pos, 3)

    def gather_state(self, bodies: Any, extra: tuple = ()) -> None:
        """Every body's state from its owner (end of a sub-cycle): the arrays of
        STATE_COLUMNS of ``bodies`` and the (N, 3) arrays ``extra``."""
        arrays = [getattr(bodies, name) for name, _ in STATE_COLUMNS] + list(extra)
        width = sum(a.shape[1] for a in arrays)
        mine = np.hstack([a[self.lo:self.hi] for a in arrays])
        full = np.empty((len(arrays[0]), width))
        counts = self.rows * width
        self.comm.Allgatherv(np.ascontiguousarray(mine),
                             [full, (counts, self.bounds[:-1] * width), self.MPI.DOUBLE])
        c = 0
        for a in arrays:
            a[:] = full[:, c:c + a.shape[1]]
            c += a.shape[1]

    def _gather(self, a: np.ndarray, width: int) -> None:
        full = np.empty_like(a)
        counts = self.rows * width
        self.comm.Allgatherv(np.ascontiguousarray(a[self.lo:self.hi]),
                             [full, (counts, self.bounds[:-1] * width), self.MPI.DOUBLE])
        a[:] = full
