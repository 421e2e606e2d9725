"""Print pip constraints that pin the packages Debian provides to Debian's versions."""
from importlib import metadata

for dist in ("numpy", "scipy", "petsc4py", "mpi4py", "fenics-dolfinx", "fenics-ffcx",
             "fenics-ufl", "fenics-basix", "matplotlib", "gmsh", "meshio", "numba", "cffi"):
    try:
        print(f"{dist}=={metadata.version(dist)}")
    except metadata.PackageNotFoundError:
        pass
