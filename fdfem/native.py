"""The shared libraries this process has loaded (for the few C functions fdfem calls
that its Python bindings do not wrap)."""
from __future__ import annotations

__all__ = ["loaded_library"]


def loaded_library(fragment: str) -> str | None:
    """Path of the first library mapped into this process whose path contains
    ``fragment`` (e.g. "libpetsc", "libmpi."), None if there is none."""
    with open("/proc/self/maps") as maps:
        for line in maps:
            path = line.split()[-1]
            if fragment in path.rsplit("/", 1)[-1]:
                return path
    return None
