"""Every dolfinx call of fdfem that differs between dolfinx releases, in one place.

fdfem runs on Debian 12's dolfinx 0.5.2 and on Debian 13's dolfinx 0.9.0.  The calls
whose names, arguments or return types differ between the two are wrapped here and
branch on the installed version (``packaging.version``, as scifem does) or on what
the module offers (``hasattr``):

=====================================  ================================  ===============================
what                                   dolfinx 0.5.2                     dolfinx 0.9
=====================================  ================================  ===============================
function spaces                        ``FunctionSpace``,                ``functionspace`` +
                                       ``VectorFunctionSpace``,          ``basix.ufl`` elements
                                       ``ufl.*Element``
element family/degree                  ``ufl_element().family()``        ``family_name`` /
                                                                         ``degree`` / ``discontinuous``
PETSc vector of a Function             ``u.vector``                      ``u.x.petsc_vec``
dofmaps (``geometry.dofmap``,          ``AdjacencyList`` (``.array``)    2D ``numpy`` array
``dofmap.list``)
bounding boxes / point collisions      ``BoundingBoxTree``,              ``bb_tree``,
                                       ``compute_collisions``            ``compute_collisions_points``
``entities_to_geometry``               ``dolfinx.cpp.mesh``              ``dolfinx.mesh``
lifting / bc scale argument            ``scale``                         ``alpha``
=====================================  ================================  ===============================

The other dolfinx calls fdfem makes (``fem.Function``, ``fem.Constant``, ``fem.form``,
``fem.dirichletbc``, ``fem.locate_dofs_*``, ``mesh.meshtags``, ``gmshio.model_to_mesh``'s
``(mesh, cell_tags, facet_tags)``, ``XDMFFile``, ``Function.eval``/``interpolate``) are
the same on both releases; those that fdfem needs in a particular shape are wrapped too,
so that a third release means editing this module alone (``tests/test_compat_boundary.py``
checks that nothing else uses the differing API).

MPI: the functions that build meshes, spaces and bounding-box trees, the assembly
functions and the ghost updates are collective (every rank of the mesh's communicator
must call them).  Those that create topology connectivity (``exterior_facets``,
``facet_cells``, ``vertex_patch_cells``, ``boundary_facet_cell``) are collective the
first time they need the facets of a mesh.  The rest act on this rank's local
(owned + ghost) data only.
"""
from __future__ import annotations

import inspect
import typing

import numpy as np
import ufl
import dolfinx
import dolfinx.fem as fem
import dolfinx.fem.assemble as fem_assemble
import dolfinx.fem.petsc as fem_petsc
import dolfinx.geometry as geometry
import dolfinx.io
import dolfinx.mesh as dmesh
from dolfinx.io import gmshio
from mpi4py import MPI
from packaging.version import Version
from petsc4py import PETSc

DOLFINX_VERSION = dolfinx.__version__
ScalarType = PETSc.ScalarType

# The new names (functionspace + basix.ufl elements, 2D dofmaps, bb_tree, x.petsc_vec,
# dolfinx.mesh.entities_to_geometry, Mesh.basix_cell) arrived between 0.6 and 0.8; fdfem
# is tested on 0.5.2 and 0.9 only, so the switch is put at 0.8, which has all of them.
_NEW_API = Version(DOLFINX_VERSION) >= Version("0.8")
if _NEW_API:
    import basix.ufl

# 0.5.2 calls the lifting / bc factor ``scale``, 0.9 ``alpha``.
_SCALE_ARG = "alpha" if "alpha" in inspect.signature(fem_petsc.apply_lifting).parameters else "scale"

__all__ = [
    "DOLFINX_VERSION", "ScalarType",
    # meshes
    "mesh_from_gmsh_model", "num_cells_local", "cell_vertex_coordinates", "exterior_facets",
    "facet_tag_lookup", "facet_cells", "vertex_patch_cells", "boundary_facet_cell",
    "facet_vertex_coordinates", "entity_midpoints", "cell_meshtags", "original_cell_indices",
    # spaces
    "taylor_hood_space", "vector_space", "scalar_space", "dg0_space", "collapse_sub",
    "sub_space_map", "element_family_degree", "dof_coordinates", "dg0_cell_dofs",
    "cell_dof_layout",
    # PETSc linear algebra
    "petsc_vec", "ghosted_vector", "create_matrix", "create_vector", "assemble_matrix",
    "assemble_vector", "SharedCSRMatrix",
    "apply_lifting", "set_bc", "ghost_update_add", "ghost_update_forward",
    # point location
    "bounding_box_tree", "colliding_cells", "points_in_mesh", "evaluate",
    # output
    "XDMFWriter",
]


def _as_2d(adjacency, rows: int | None = None) -> np.ndarray:
    """A constant-width adjacency (0.5.2 ``AdjacencyList``, 0.9 2D array) as a 2D array."""
    if isinstance(adjacency, np.ndarray):
        return adjacency if adjacency.ndim == 2 else adjacency.reshape(rows, -1)
    rows = len(adjacency.offsets) - 1 if rows is None else rows
    return np.asarray(adjacency.array).reshape(rows, -1)


# --- meshes -----------------------------------------------------------------------
def mesh_from_gmsh_model(model, comm: MPI.Comm, rank: int = 0, gdim: int = 2):
    """Distribute the gmsh model built on ``rank``; returns (mesh, cell_tags, facet_tags).

    Collective on ``comm``.
    """
    return gmshio.model_to_mesh(model, comm, rank, gdim=gdim)


def num_cells_local(mesh) -> int:
    """Number of cells owned by this rank (ghosts excluded)."""
    return mesh.topology.index_map(mesh.topology.dim).size_local


def cell_vertex_coordinates(mesh, include_ghosts: bool = True) -> np.ndarray:
    """Array (ncells, nverts_per_cell, 3) of cell vertex coordinates (geometry nodes of
    the first-order part); simplices only."""
    tdim = mesh.topology.dim
    ncells = mesh.topology.index_map(tdim).size_local
    if include_ghosts:
        ncells += mesh.topology.index_map(tdim).num_ghosts
    dofs = _as_2d(mesh.geometry.dofmap)
    return mesh.geometry.x[dofs[:ncells, :tdim + 1]]


def exterior_facets(mesh) -> np.ndarray:
    """Indices of the boundary facets owned or ghosted on this rank."""
    mesh.topology.create_connectivity(mesh.topology.dim - 1, mesh.topology.dim)
    return dmesh.exterior_facet_indices(mesh.topology)


def facet_tag_lookup(facet_tags, tag: int) -> np.ndarray:
    """Facets carrying ``tag``."""
    return facet_tags.indices[facet_tags.values == tag]


def facet_cells(mesh, facets) -> np.ndarray:
    """Local cells (owned and ghost) adjacent to the given local facets."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    conn = mesh.topology.connectivity(tdim - 1, tdim)
    facets = np.asarray(facets, dtype=np.int32)
    if len(facets) == 0:
        return np.zeros(0, dtype=np.int32)
    return np.unique(np.concatenate([conn.links(f) for f in facets])).astype(np.int32)


def vertex_patch_cells(mesh, facets) -> np.ndarray:
    """Local cells that share a vertex with one of the given facets (the support of a
    Lagrange function whose dofs on those facets are nonzero)."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, 0)
    mesh.topology.create_connectivity(0, tdim)
    f2v = mesh.topology.connectivity(tdim - 1, 0)
    v2c = mesh.topology.connectivity(0, tdim)
    facets = np.asarray(facets, dtype=np.int32)
    if len(facets) == 0:
        return np.zeros(0, dtype=np.int32)
    verts = np.unique(np.concatenate([f2v.links(f) for f in facets]))
    return np.unique(np.concatenate([v2c.links(v) for v in verts])).astype(np.int32)


def boundary_facet_cell(mesh, facets) -> np.ndarray:
    """The (one) cell adjacent to each boundary facet, aligned with ``facets``."""
    tdim = mesh.topology.dim
    mesh.topology.create_connectivity(tdim - 1, tdim)
    conn = mesh.topology.connectivity(tdim - 1, tdim)
    return np.array([conn.links(f)[0] for f in np.asarray(facets, dtype=np.int32)], dtype=np.int32)


def facet_vertex_coordinates(mesh, facets) -> np.ndarray:
    """Coordinates (n, vertices per facet, 3) of the vertices of local ``facets``.

    dolfinx 0.9's ``entities_to_geometry`` divides by zero on an empty list (a rank
    without such facets), so that case is answered here.
    """
    facets = np.asarray(facets, dtype=np.int32)
    fdim = mesh.topology.dim - 1
    if len(facets) == 0:
        return np.zeros((0, fdim + 1, 3))  # simplex facets of a first-order mesh
    if _NEW_API:
        nodes = dmesh.entities_to_geometry(mesh, fdim, facets, False)
    else:
        import dolfinx.cpp.mesh as cmesh
        nodes = cmesh.entities_to_geometry(getattr(mesh, "_mesh", mesh), fdim, facets, False)
    return mesh.geometry.x[nodes]


def entity_midpoints(mesh, dim: int, entities) -> np.ndarray:
    """Midpoints (n, 3) of local entities of dimension ``dim``."""
    return dmesh.compute_midpoints(mesh, dim, np.asarray(entities, dtype=np.int32))


def cell_meshtags(mesh, cells, value: int = 1):
    """Cell tags ``value`` on the given local cells (sorted, unique)."""
    cells = np.unique(np.asarray(cells, dtype=np.int32))
    return dmesh.meshtags(mesh, mesh.topology.dim, cells, np.full(len(cells), value, np.int32))


def original_cell_indices(mesh) -> np.ndarray:
    """Index of each local cell (owned, then ghosts) in the mesh as it was read/built:
    the same cell has the same index whatever the partition."""
    return np.asarray(mesh.topology.original_cell_index, dtype=np.int64)


# --- spaces (collective on the mesh's communicator) ------------------------------------
def taylor_hood_space(mesh, degree: int = 2):
    """Mixed space P_k^d / P_{k-1} (Taylor--Hood) on ``mesh``, d the geometric dimension."""
    if _NEW_API:
        cell = mesh.basix_cell()
        ve = basix.ufl.element("Lagrange", cell, degree, shape=(mesh.geometry.dim,))
        pe = basix.ufl.element("Lagrange", cell, degree - 1)
        return fem.functionspace(mesh, basix.ufl.mixed_element([ve, pe]))
    cell = mesh.ufl_cell()
    ve = ufl.VectorElement("Lagrange", cell, degree)
    pe = ufl.FiniteElement("Lagrange", cell, degree - 1)
    return fem.FunctionSpace(mesh, ufl.MixedElement([ve, pe]))


def vector_space(mesh, degree: int = 2, family: str = "Lagrange", dim: int | None = None):
    """Vector-valued space (``dim`` components, default the geometric dimension)."""
    if _NEW_API:
        return fem.functionspace(mesh, (family, degree, (dim or mesh.geometry.dim,)))
    return fem.VectorFunctionSpace(mesh, (family, degree), dim=dim)


def scalar_space(mesh, degree: int = 1, family: str = "Lagrange"):
    """Scalar space of the given family and degree."""
    if _NEW_API:
        return fem.functionspace(mesh, (family, degree))
    return fem.FunctionSpace(mesh, (family, degree))


def dg0_space(mesh):
    """Piecewise constants, one dof per cell: the home of the colour function."""
    return scalar_space(mesh, 0, "DG")


def collapse_sub(space, i: int):
    """(collapsed subspace, dofs of the subspace in the parent).  Collective."""
    return space.sub(i).collapse()


def sub_space_map(parent, i: int, space) -> np.ndarray:
    """For each (unrolled) local dof of ``space`` -- a fresh space with the same element as
    ``parent.sub(i)`` -- the index of the same dof in ``parent``.

    dolfinx 0.5.2's ``parent.sub(i).collapse()`` loses the dof transformations of
    elements that need them (P3 and up on gmsh meshes): functions in the collapsed space
    are wrong there.  A fresh space plus this map avoids the collapse (on both releases,
    so that both run the same code).
    """
    mesh = parent.mesh
    tdim = mesh.topology.dim
    imap = mesh.topology.index_map(tdim)
    ncells = imap.size_local + imap.num_ghosts
    bs = space.dofmap.index_map_bs
    sub = _as_2d(parent.sub(i).dofmap.list, ncells)
    own = _as_2d(space.dofmap.list, ncells)
    unrolled = (own[:, :, None] * bs + np.arange(bs)).reshape(ncells, -1)
    out = np.empty((space.dofmap.index_map.size_local + space.dofmap.index_map.num_ghosts) * bs,
                   dtype=np.int32)
    out[unrolled.ravel()] = sub.ravel()
    return out


def element_family_degree(space) -> tuple[str, int, bool]:
    """(family, degree, discontinuous) of a space's (sub-)element: family ``"P"`` for
    Lagrange (continuous or not), else the release's name for it."""
    el = space.ufl_element()
    if _NEW_API:
        return el.family_name, int(el.degree), bool(el.discontinuous)
    family = el.family()
    if family in ("Lagrange", "P", "Q", "CG"):
        return "P", int(el.degree()), False
    if family in ("Discontinuous Lagrange", "DG", "DQ"):
        return "P", int(el.degree()), True
    return family, int(el.degree()), False


def dof_coordinates(space) -> np.ndarray:
    """Coordinates (n_local_with_ghosts, 3) of the dofs (blocks) of a Lagrange space."""
    return space.tabulate_dof_coordinates()


def dg0_cell_dofs(space) -> np.ndarray:
    """Dof of each local cell (owned, then ghosts) of a DG0 space."""
    return _as_2d(space.dofmap.list).astype(np.int64).reshape(-1)


def cell_dof_layout(space) -> tuple[np.ndarray, int]:
    """(cell -> dofs array (ncells_local, dofs per cell), block size) of a space."""
    dm = space.dofmap
    return _as_2d(dm.list).reshape(-1, dm.dof_layout.num_dofs), dm.index_map_bs


# --- PETSc linear algebra ---------------------------------------------------------
def petsc_vec(u: fem.Function) -> PETSc.Vec:
    """The PETSc vector that wraps ``u``'s dofs (with ghosts)."""
    return u.x.petsc_vec if _NEW_API else u.vector


def ghosted_vector(space) -> PETSc.Vec:
    """A new ghosted PETSc vector of ``space`` that owns its memory (collective).  The
    function whose vector is duplicated is kept alive until the copy exists: 0.9's
    ``x.petsc_vec`` dies with its function, and ``petsc_vec(fem.Function(V)).duplicate()``
    crashed in VecDuplicate there."""
    u = fem.Function(space)             # alive until the copy is returned
    return petsc_vec(u).duplicate()


# Same signature on both releases; collective on the form's mesh communicator.
create_matrix = fem_petsc.create_matrix
create_vector = fem_petsc.create_vector
assemble_matrix = fem_petsc.assemble_matrix
assemble_vector = fem_petsc.assemble_vector


class SharedCSRMatrix:
    """A serial PETSc AIJ matrix whose values are those of dolfinx's own CSR matrix of the
    form (``la.MatrixCSR``, the same array): :meth:`assemble` fills them by dolfinx's CSR
    assembly, which inserts without PETSc's local-to-global map and row search (DFG 2D-2
    level 1, the P2 momentum matrix: 4.4-4.6 ms a step against 5.9-6.2).  One rank only
    (a distributed AIJ matrix keeps its own arrays)."""

    def __init__(self, form) -> None:
        self.csr = fem_assemble.create_matrix(form)             # la.MatrixCSR, both releases
        self.form = form
        n = len(self.csr.indptr) - 1
        self.values = self.csr.data                             # a view of the CSR's values
        self.A = PETSc.Mat().createAIJWithArrays(
            (n, n), (self.csr.indptr.astype(PETSc.IntType), self.csr.indices.astype(PETSc.IntType),
                     self.values), comm=PETSc.COMM_SELF)
        self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)

    def assemble(self) -> None:
        """Zero the values, assemble the form into them, then the matrix's assembly (a
        new state, so that a preconditioner sees the new values)."""
        self.values[:] = 0.0
        fem_assemble.assemble_matrix(self.csr, self.form)
        self.A.assemble()


def apply_lifting(b: PETSc.Vec, a, bcs, x0=(), scale: float = 1.0) -> None:
    """b <- b - scale * A_j (g_j - x0_j) for the Dirichlet rows (local; no communication).

    ``scale`` is 0.5.2's name, ``alpha`` 0.9's.
    """
    fem_petsc.apply_lifting(b, a, bcs=bcs, x0=list(x0), **{_SCALE_ARG: scale})


def set_bc(b: PETSc.Vec, bcs, x0: PETSc.Vec | None = None, scale: float = 1.0) -> None:
    """b <- scale * (g - x0) on the Dirichlet rows (owned rows; no communication)."""
    fem_petsc.set_bc(b, bcs, x0, **{_SCALE_ARG: scale})


def ghost_update_add(vec: PETSc.Vec) -> None:
    """Reverse scatter: add ghost contributions to their owners.  Collective."""
    vec.ghostUpdate(addv=PETSc.InsertMode.ADD_VALUES, mode=PETSc.ScatterMode.REVERSE)


def ghost_update_forward(vec: PETSc.Vec) -> None:
    """Forward scatter: copy owned values to the ghosts.  Collective."""
    vec.ghostUpdate(addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)


# --- point location ---------------------------------------------------------------
def bounding_box_tree(mesh, dim: int | None = None, entities=None):
    """Bounding-box tree of local entities of dimension ``dim`` (default: the cells).

    Collective on the mesh's communicator (the tree also holds the ranks' global boxes).
    """
    dim = mesh.topology.dim if dim is None else dim
    if _NEW_API:
        ents = None if entities is None else np.asarray(entities, dtype=np.int32)
        return geometry.bb_tree(mesh, dim, ents)
    if entities is None:
        return geometry.BoundingBoxTree(mesh, dim)
    return geometry.BoundingBoxTree(mesh, dim, np.asarray(entities, dtype=np.int32))


def _colliding(mesh, tree, points: np.ndarray):
    """AdjacencyList point -> local cells containing it."""
    if _NEW_API:
        candidates = geometry.compute_collisions_points(tree, points)
    else:
        candidates = geometry.compute_collisions(tree, points)
    return geometry.compute_colliding_cells(mesh, candidates, points)


def colliding_cells(mesh, tree, points: np.ndarray) -> np.ndarray:
    """For each point (n, 3), one local cell that contains it, or -1."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    cells = np.full(len(points), -1, dtype=np.int32)
    if len(points) == 0:
        return cells
    colliding = _colliding(mesh, tree, points)
    offsets = np.asarray(colliding.offsets)
    hit = np.flatnonzero(np.diff(offsets) > 0)          # the first cell of each point's links
    cells[hit] = np.asarray(colliding.array)[offsets[hit]]
    return cells


def points_in_mesh(mesh, tree, points: np.ndarray) -> np.ndarray:
    """Boolean (n,): does a local cell (owned or ghost) contain each point (n, 3)?"""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    return np.diff(_colliding(mesh, tree, points).offsets) > 0


def evaluate(u: fem.Function, points: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Values (n, value_size) of u at points (n, 3) in the given local cells.

    ``Function.eval`` of dolfinx 0.5.2 drops the point axis for a single point.
    """
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    size = int(np.prod(u.ufl_shape)) if u.ufl_shape else 1
    if len(points) == 0:
        return np.zeros((0, size))
    return np.asarray(u.eval(points, np.asarray(cells, dtype=np.int32))).reshape(len(points), size)


# --- output -----------------------------------------------------------------------
class XDMFWriter:
    """An XDMF time series of functions on one mesh, readable by ParaView.

    Both releases write a function only if it lives on the mesh's own (first-order)
    geometry or is cell-wise constant, so higher-order fields are interpolated to P1
    (vector or scalar) first.  Construction, ``write`` and ``close`` are collective.
    """

    def __init__(self, comm: MPI.Comm, path: str, mesh) -> None:
        self.file = dolfinx.io.XDMFFile(comm, str(path), "w")
        self.file.write_mesh(mesh)
        self.mesh = mesh
        self._p1: dict[str, fem.Function] = {}

    def write(self, functions: typing.Sequence[fem.Function], t: float) -> None:
        for f in functions:
            out = self._as_p1(f)
            self.file.write_function(out, t)

    def _as_p1(self, f: fem.Function) -> fem.Function:
        family, degree, discontinuous = element_family_degree(f.function_space)
        if family == "P" and (degree, discontinuous) in ((1, False), (0, True)):
            return f
        key = f.name
        if key not in self._p1:
            shape = f.ufl_shape
            V = (vector_space(self.mesh, 1, dim=shape[0]) if shape
                 else scalar_space(self.mesh, 1))
            self._p1[key] = fem.Function(V, name=f.name)
        out = self._p1[key]
        out.interpolate(f)
        return out

    def close(self) -> None:
        self.file.close()
