"""The DEM sub-cycle split across MPI ranks by body index ranges, with ghost bodies.

Rank r owns the bodies lo_r..hi_r-1 (a lattice population is numbered layer by layer,
so a range is a slab of the box).  It computes the pairs with one of its bodies (a pair
across two ranks on both, with the same numbers: the same history on both) and the
wall contacts of its bodies (their histories stay with it) and integrates its own
bodies only.  Per DEM step one small all-to-all exchange, inside the numba loop of
:mod:`fdfem.dem.split_kernels`: the owners send the states (x, v, w) of the *ghosts*
(the other ranks' bodies in a rank's pairs) with their rebuild flag.  When any rank's
body has moved by half the skin, every rank gathers all positions and rebuilds its
lists (then the ghost lists are exchanged anew).  At the end of a sub-cycle every rank
gathers every body's state: between sub-cycles all ranks hold the same bodies, as the
rest of fdfem expects; there the ranges are moved to equal work
(:meth:`GhostExchange.balanced_bounds`) when the ranks' loads differ.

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
# a step's cost on a rank, in ns (kernel profile at N = 8000, bench_dem.py --profile):
# per own body (its pass), per pair of the Verlet list with i its own (the distance
# test), per such pair touching (the contact law)
BODY_WORK, PAIR_WORK, TOUCH_WORK = 9.0, 2.0, 50.0
# the ranges are moved when the most loaded rank has this much more than the mean
IMBALANCE = 1.03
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
        from fdfem.dem.mpi_calls import handles
        self._mpi = np.array(handles(comm), np.int64)
        # this rank's wall time in the exchanges, in the steps, in the rebuilds
        self.seconds = np.zeros(3)

    def set_bounds(self, bounds: np.ndarray) -> None:
        """New index ranges (the ghost lists must be set anew after this)."""
        self.bounds = np.asarray(bounds, np.int64)
        self.lo, self.hi = int(self.bounds[self.comm.rank]), int(self.bounds[self.comm.rank + 1])
        self.rows = self.bounds[1:] - self.bounds[:-1]

    def balanced_bounds(self, work: np.ndarray) -> np.ndarray | None:
        """Index ranges of equal estimated work, from every rank's ``work`` per own body;
        None while the present ranges are within IMBALANCE of the mean (every rank gets
        the same answer)."""
        full = np.empty(int(self.bounds[-1]))
        self.comm.Allgatherv(np.ascontiguousarray(work), [full, (self.rows, self.bounds[:-1]),
                                                           self.MPI.DOUBLE])
        total = np.concatenate([[0.0], np.cumsum(full)])
        size = self.comm.size
        loads = total[self.bounds[1:]] - total[self.bounds[:-1]]
        if loads.max() <= IMBALANCE * total[-1] / size:
            return None
        inner = np.searchsorted(total, total[-1] * np.arange(1, size) / size)
        bounds = np.concatenate([[0], np.clip(inner, 1, len(full) - 1), [len(full)]])
        return np.maximum.accumulate(bounds).astype(np.int64)

    @property
    def own(self) -> np.ndarray:
        return np.array([self.lo, self.hi], np.int64)

    def set_ghosts(self, pair_i: np.ndarray, pair_j: np.ndarray) -> None:
        """New ghost lists from this rank's pairs; the owners learn what to send, and the
        exchange's buffers are laid out: to (from) each rank its bodies' (ghosts') x, v, w
        (GHOST_COLUMNS values each, in index order), then one flag slot."""
        held = np.zeros(int(self.bounds[-1]), bool)
        held[pair_i] = True
        held[pair_j] = True
        held[self.lo:self.hi] = False
        g = np.flatnonzero(held)
        self.ghosts = g
        owner = np.searchsorted(self.bounds, g, side="right") - 1
        self.ghost_counts = np.bincount(owner, minlength=self.comm.size).astype(np.int64)
        self.sent_counts = np.empty_like(self.ghost_counts)
        self.comm.Alltoall(self.ghost_counts, self.sent_counts)
        self.sent = np.empty(int(self.sent_counts.sum()), np.int64)
        gd, sd = np.cumsum(self.ghost_counts) - self.ghost_counts, np.cumsum(self.sent_counts) - self.sent_counts
        self.comm.Alltoallv([g, (self.ghost_counts, gd), self.MPI.INT64_T],
                            [self.sent, (self.sent_counts, sd), self.MPI.INT64_T])
        to = np.repeat(np.arange(self.comm.size), self.sent_counts)
        self.ghost_offset = np.arange(len(g), dtype=np.int64) * GHOST_COLUMNS + owner
        self.sent_offset = np.arange(len(self.sent), dtype=np.int64) * GHOST_COLUMNS + to
        sc, rc = self.sent_counts * GHOST_COLUMNS + 1, self.ghost_counts * GHOST_COLUMNS + 1
        self.flags = np.cumsum(sc) - 1                 # my flag in each rank's block
        self.flags_in = np.cumsum(rc) - 1              # each rank's flag in what I receive
        self.send = np.zeros(int(sc.sum()))
        self.recv = np.zeros(int(rc.sum()))
        send_spec = sc.astype(np.int32), (np.cumsum(sc) - sc).astype(np.int32)
        recv_spec = rc.astype(np.int32), (np.cumsum(rc) - rc).astype(np.int32)
        # what the kernels of fdfem.dem.split_kernels take (layout there; they exchange)
        self.arrays = (self.send, *send_spec, self.recv, *recv_spec, self.flags_in, self.ghosts,
                       self.ghost_offset, self.sent, self.sent_offset, self.flags, self._mpi,
                       self.seconds)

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
