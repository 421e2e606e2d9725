"""MPI called from inside numba kernels: the split DEM sub-cycle
(:mod:`fdfem.dem.split_kernels`) exchanges its ghosts every step without returning to
Python, where a call of the step's kernel (unboxing its ~40 arrays) and mpi4py's
Alltoallv cost more than the exchange itself.

The MPI library mpi4py has loaded is made visible to numba's linker, and its C
functions are declared as external symbols (so the kernels that call them can be
cached).  Their pointer and handle arguments are passed as machine-word integers
(``array.ctypes.data``, ``MPI._handleof``), which the x86-64 and AArch64 calling
conventions pass as they pass pointers (an MPICH handle, a 32-bit int, too).
"""
from __future__ import annotations

import llvmlite.binding as llvm
from mpi4py import MPI
from numba import types

from fdfem.native import loaded_library

__all__ = ["alltoallv", "handles", "wtime"]

_library = loaded_library("libmpi.") or loaded_library("libmpich")
if _library is None:            # pragma: no cover - mpi4py always links one
    raise ImportError("fdfem.dem.mpi_calls: no MPI library is loaded in this process")
llvm.load_library_permanently(_library)

_word = types.intp
# MPI_Alltoallv(sendbuf, sendcounts, sdispls, sendtype, recvbuf, recvcounts, rdispls,
#               recvtype, comm); counts and displacements are int32 arrays
alltoallv = types.ExternalFunction("MPI_Alltoallv", types.int32(*[_word] * 9))
wtime = types.ExternalFunction("MPI_Wtime", types.float64())   # seconds


def handles(comm: MPI.Comm) -> tuple[int, int]:
    """(MPI_DOUBLE, the communicator) as the integers the kernels pass on."""
    return MPI._handleof(MPI.DOUBLE), MPI._handleof(comm)
