"""The DEM sub-cycle split across MPI ranks (:mod:`fdfem.dem.split`), as numba kernels:
one call runs the steps up to the next neighbour-list rebuild, with the ghost exchange
of every step inside (:mod:`fdfem.dem.mpi_calls`).

``exchange`` = (send, send_counts, send_displs, recv, recv_counts, recv_displs, flags_in,
ghosts, ghost_offset, sent, sent_offset, flags, mpi, seconds): the buffers and int32 counts of
the all-to-all (:class:`fdfem.dem.split.GhostExchange`), where each rank's rebuild flag
sits in what is received, this rank's ghosts and where their states are received, its
bodies the others hold as ghosts and where they are sent, where its own flag goes, and
mpi = [MPI_DOUBLE, communicator] handles, and seconds = [in the exchange, in the steps, in
the rebuilds], this rank's wall time (the time in the exchange is mostly the wait for a
slower rank; the kernels add the first two, the caller the third).
"""
from __future__ import annotations

import numba

from fdfem.dem.kernels import contact_substep, has_dashpot, next_substep
from fdfem.dem.mpi_calls import alltoallv, wtime

__all__ = ["pack_ghosts", "split_substep", "split_steps"]


@numba.njit(cache=True)
def pack_ghosts(send, sent, sent_offset, flags, pos, vel, omega, moved):
    """Into the exchange's send buffer: x, v, w of this rank's bodies ``sent`` (that
    other ranks hold as ghosts) at ``sent_offset`` and the rebuild flag at ``flags``
    (one slot per destination rank; layout of :class:`fdfem.dem.split.GhostExchange`)."""
    for k in range(sent.shape[0]):
        b, o = sent[k], sent_offset[k]
        for a in range(3):
            send[o + a] = pos[b, a]
            send[o + 3 + a] = vel[b, a]
            send[o + 6 + a] = omega[b, a]
    for k in range(flags.shape[0]):
        send[flags[k]] = 1.0 if moved else 0.0


@numba.njit(cache=True)
def split_substep(last, dt, dim, skin, sphere, others, bodies, loads, lists, walls, par, counts,
                  damped, idx, recv, flags_in, ghosts, ghost_offset, send, sent, sent_offset,
                  flags):
    """One DEM step of the split sub-cycle on this rank, with the ghosts' states just
    received; -1 (nothing done) if a rank's rebuild flag in ``recv`` (at ``flags_in``) is
    set.  Else: the ghosts unpacked from ``recv``; the contacts of this rank's bodies
    (:func:`contact_substep`; no rebuild, the caller does it between exchanges; the
    squeeze dashpot if ``damped``); the ghosts' load rows cleared (their owner has the
    full loads); the closing kick and, unless ``last``, the opening kick and drift of the
    next step (:func:`next_substep` on ``idx``); the states the other ranks need next
    packed into ``send`` (:func:`pack_ghosts`).  Returns 1 if one of this rank's bodies
    has moved by half the skin, else 0."""
    pos, vel, omega = bodies[0], bodies[1], bodies[4]
    cforce, ctorque = loads[0], loads[1]
    for k in range(flags_in.shape[0]):
        if recv[flags_in[k]] != 0.0:
            return -1
    for k in range(ghosts.shape[0]):
        g, o = ghosts[k], ghost_offset[k]
        for a in range(3):
            pos[g, a] = recv[o + a]
            vel[g, a] = recv[o + 3 + a]
            omega[g, a] = recv[o + 6 + a]
    contact_substep(False, dt, True, skin, bodies, loads, lists, walls, par, counts, damped)
    for k in range(ghosts.shape[0]):
        g = ghosts[k]
        for a in range(3):
            cforce[g, a] = 0.0
            ctorque[g, a] = 0.0
    moved = next_substep(last, dt, dim, skin, sphere, others, bodies, loads, lists, idx)
    pack_ghosts(send, sent, sent_offset, flags, pos, vel, omega, moved)
    return 1 if moved else 0


@numba.njit(cache=True)
def split_steps(first, nsteps, dt, dim, skin, sphere, others, bodies, loads, lists, walls, par,
                counts, idx, exchange):
    """Steps ``first``..``nsteps``-1 of a split sub-cycle, each after the exchange of the
    ghosts' states (this rank's packed by the step before, or by the caller for the
    first); returns the step at which a rank's rebuild flag came in (the caller rebuilds
    the lists, packs, and calls again from it), or ``nsteps`` when done."""
    (send, send_counts, send_displs, recv, recv_counts, recv_displs, flags_in, ghosts,
     ghost_offset, sent, sent_offset, flags, mpi, seconds) = exchange
    damped = has_dashpot(loads[5], lists[9])
    for s in range(first, nsteps):
        t0 = wtime()
        alltoallv(send.ctypes.data, send_counts.ctypes.data, send_displs.ctypes.data, mpi[0],
                  recv.ctypes.data, recv_counts.ctypes.data, recv_displs.ctypes.data, mpi[0],
                  mpi[1])
        t1 = wtime()
        seconds[0] += t1 - t0
        r = split_substep(s == nsteps - 1, dt, dim, skin, sphere, others, bodies, loads, lists,
                         walls, par, counts, damped, idx, recv, flags_in, ghosts, ghost_offset,
                         send, sent, sent_offset, flags)
        seconds[1] += wtime() - t1
        if r < 0:
            return s
    return nsteps
