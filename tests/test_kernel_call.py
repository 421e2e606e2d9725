"""fdfem.dem.kernel_call: a kernel called through KernelCall gives what the numba
dispatcher gives, and types again when an argument is a new array or a new scalar type."""
import numba
import numpy as np

from fdfem.dem.kernel_call import KernelCall


@numba.njit(cache=False)
def _weighted_sum(scale, arrays):
    first, second = arrays
    return scale * (first.sum() + second.sum())


def test_same_arrays_are_called_without_typing_again():
    a, b = np.arange(4, dtype=np.int64), np.linspace(0.0, 1.0, 3)
    call = KernelCall(_weighted_sum)
    assert call(2, (a, b)) == _weighted_sum(2, (a, b)) == 2 * (6 + 1.5)
    entry = call._entry
    b[:] = [0.25, 0.25, 0.25]               # values change in place: same overload
    assert call(2, (a, b)) == 2 * (6 + 0.75)
    assert call._entry is entry


def test_new_arrays_or_scalar_types_are_typed_again():
    a, b = np.arange(4, dtype=np.int64), np.linspace(0.0, 1.0, 3)
    call = KernelCall(_weighted_sum)
    call(2, (a, b))
    c = np.full(4, 0.5)                     # a float array where an int64 one was
    assert call(2, (c, b)) == 2 * (2.0 + 1.5)
    assert call(0.5, (c, b)) == 0.5 * (2.0 + 1.5)   # a float scale where an int was
    strided = np.arange(8.0)[::2]           # a non-contiguous array: layout 'A'
    assert call(1, (strided, b)) == 12.0 + 1.5


def test_new_arrays_of_a_known_type_reuse_its_overload():
    """A new array of the same dtype, ndim, layout and flags is not typed again (the
    split DEM's exchange buffers after a rebuild); a read-only one is."""
    a, b = np.arange(4, dtype=np.int64), np.linspace(0.0, 1.0, 3)
    call = KernelCall(_weighted_sum)
    call(2, (a, b))
    entry = call._entry
    assert call(2, (a.copy(), np.ones(5))) == 2 * (6 + 5.0)
    assert call._entry is entry
    frozen = np.ones(2)
    frozen.flags.writeable = False
    assert call(2, (a, frozen)) == 2 * (6 + 2.0)
    assert call._entry is not entry and len(call._entries) == 2
