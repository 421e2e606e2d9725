"""Calling a numba kernel without typing its arguments again on every call.

The DEM kernels take the bodies, loads, lists and walls as tuples of arrays
(:meth:`fdfem.dem.system.DemSystem._body_arrays` and friends).  numba types a tuple
argument in Python, element by element, on every call: for the 38 arrays of one
:func:`fdfem.dem.kernels.substeps` call that is 0.48 ms (measured on the 50 disks of
``disks-cavity``, AMD EPYC), about nine tenths of a whole fluid step's DEM sub-cycle.
:class:`KernelCall` types the arguments once and calls the compiled entry point
directly for as long as the same array objects are passed (an array's dtype, ndim and
layout cannot change, so the same objects have the same types); new arrays (grown pair
lists) or other scalar types are typed again.
"""
from __future__ import annotations

from typing import Any, Callable, Hashable

import numpy as np
from numba.core.typing.typeof import Purpose, typeof


def _identity(arg: Any) -> Hashable:
    """What decides the numba type of ``arg`` here: an array's identity, a tuple's
    members', and the Python type of anything else (a scalar)."""
    if isinstance(arg, np.ndarray):
        return id(arg)
    if isinstance(arg, tuple):
        return tuple(_identity(a) for a in arg)
    return type(arg)


def _type_key(arg: Any) -> Hashable:
    """What numba's type of ``arg`` is made of (an array's dtype, ndim, layout, whether
    writeable and aligned; a scalar's Python type), found in ~1 us where numba's typeof
    takes ~6 us an array: new arrays of known types (the split DEM's exchange buffers
    after a rebuild) find their overload without typing."""
    if isinstance(arg, np.ndarray):
        f = arg.flags
        return (arg.dtype, arg.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned)
    if isinstance(arg, tuple):
        return tuple(_type_key(a) for a in arg)
    return type(arg)


class KernelCall:
    """``kernel(*args)`` through the overload typed at the last call with other
    arguments.  The arguments of that call are kept alive, so that their ids cannot be
    reused by new arrays while they are the key."""

    def __init__(self, kernel: Any) -> None:
        self.kernel = kernel
        self._key: Hashable = None
        self._entry: Callable | None = None
        self._kept: tuple = ()
        self._entries: dict[Hashable, Callable] = {}    # by _type_key of the arguments

    def __call__(self, *args: Any) -> Any:
        return self.entry(*args)(*args)

    def entry(self, *args: Any) -> Callable:
        """The compiled overload for arguments of the types of ``args``: a loop that
        passes the same arrays many times calls it directly (the key of their identity
        costs ~10 us for the 40 arrays of a split DEM step)."""
        key = _identity(args)
        if self._entry is None or key != self._key:
            types = _type_key(args)
            if types not in self._entries:
                signature = tuple(typeof(a, Purpose.argument) for a in args)
                self._entries[types] = self.kernel.compile(signature)
            self._entry = self._entries[types]
            self._key, self._kept = key, args
        return self._entry
