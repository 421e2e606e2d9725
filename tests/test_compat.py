"""The dolfinx-version layer: shapes that callers rely on, on dolfinx 0.5.2 and 0.9."""
from pathlib import Path

import numpy as np
from dolfinx import fem, mesh
from mpi4py import MPI

from fdfem import compat


def test_evaluate_keeps_the_point_axis_for_one_point():
    """Function.eval of dolfinx 0.5.2 returns a flat array for one point; evaluate does not."""
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    V = compat.vector_space(msh, 2)
    u = fem.Function(V)
    u.interpolate(lambda x: np.vstack([x[0] + 2 * x[1], x[0] * x[1]]))
    tree = compat.bounding_box_tree(msh)
    for n in (0, 1, 3):
        pts = np.column_stack([np.linspace(0.1, 0.9, n), np.full(n, 0.3), np.zeros(n)])
        cells = compat.colliding_cells(msh, tree, pts)
        own = cells >= 0
        vals = compat.evaluate(u, pts[own], cells[own])
        assert vals.shape == (int(own.sum()), 2)
        exact = np.column_stack([pts[own, 0] + 2 * pts[own, 1], pts[own, 0] * pts[own, 1]])
        assert np.allclose(vals, exact, atol=1e-12)


def test_cell_vertex_coordinates_are_the_cells_vertices():
    """(ncells, 3, 3) on triangles; owned cells first, ghosts after; areas sum to 1."""
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    owned = compat.cell_vertex_coordinates(msh, include_ghosts=False)
    every = compat.cell_vertex_coordinates(msh)
    assert owned.shape == (compat.num_cells_local(msh), 3, 3)
    assert np.array_equal(every[:len(owned)], owned)
    e1, e2 = owned[:, 1, :2] - owned[:, 0, :2], owned[:, 2, :2] - owned[:, 0, :2]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    assert np.isclose(msh.comm.allreduce(area, op=MPI.SUM), 1.0)


def test_spaces_and_their_elements():
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 3, 3)
    W = compat.taylor_hood_space(msh, 2)
    assert W.num_sub_spaces == 2
    V, Q = compat.vector_space(msh, 2), compat.scalar_space(msh, 1)
    assert compat.element_family_degree(V) == ("P", 2, False)
    assert compat.element_family_degree(Q) == ("P", 1, False)
    assert compat.element_family_degree(compat.dg0_space(msh)) == ("P", 0, True)
    M = compat.vector_space(msh, 0, "DG", dim=5)
    assert fem.Function(M).ufl_shape == (5,)
    # W's velocity dofs, reached without collapse (sub_space_map) and by collapse
    vmap = compat.sub_space_map(W, 0, V)
    V0, dofs = compat.collapse_sub(W, 0)
    assert len(dofs) == len(vmap) and set(np.asarray(dofs)) == set(vmap)
    w, u = fem.Function(W), fem.Function(V)
    u.interpolate(lambda x: np.vstack([x[0] + 3 * x[1], x[0] * x[1]]))
    w.x.array[vmap] = u.x.array
    assert np.allclose(w.x.array[vmap], u.x.array)


def test_dofmap_arrays():
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 3, 3)
    D = compat.dg0_space(msh)
    dofs = compat.dg0_cell_dofs(D)
    imap = msh.topology.index_map(2)
    assert dofs.shape == (imap.size_local + imap.num_ghosts,)
    cells, bs = compat.cell_dof_layout(compat.vector_space(msh, 2))
    assert cells.shape == (len(dofs), 6) and bs == 2
    assert len(compat.original_cell_indices(msh)) == len(dofs)


def test_petsc_vec_is_the_functions_storage_and_lifting_scale():
    """petsc_vec shares u.x.array; set_bc's scale (alpha in 0.9) multiplies the bc value."""
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 3, 3)
    Q = compat.scalar_space(msh, 1)
    u = fem.Function(Q)
    vec = compat.petsc_vec(u)
    vec.set(2.0)
    compat.ghost_update_forward(vec)
    assert np.allclose(u.x.array, 2.0)
    g = fem.Function(Q)
    g.x.array[:] = 1.0
    facets = compat.exterior_facets(msh)
    bc = fem.dirichletbc(g, fem.locate_dofs_topological(Q, 1, facets))
    compat.set_bc(vec, [bc], None, 3.0)
    nown = Q.dofmap.index_map.size_local
    rows = bc.dof_indices()[0]
    rows = rows[rows < nown]
    assert np.allclose(u.x.array[rows], 3.0)


def test_facet_vertex_coordinates_lie_on_the_boundary():
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 4, 4)
    facets = compat.exterior_facets(msh)
    x = compat.facet_vertex_coordinates(msh, facets)
    assert x.shape == (len(facets), 2, 3)
    on = np.isclose(x[..., :2], 0.0) | np.isclose(x[..., :2], 1.0)
    assert on.any(axis=-1).all()
    cells = compat.boundary_facet_cell(msh, facets)
    assert len(cells) == len(facets)


def test_xdmf_writes_p2_and_dg0_fields(tmp_path):
    comm = MPI.COMM_WORLD
    path = comm.bcast(str(tmp_path / "fields.xdmf"), root=0)
    msh = mesh.create_unit_square(comm, 3, 3)
    u = fem.Function(compat.vector_space(msh, 2), name="velocity")
    u.interpolate(lambda x: np.vstack([x[0], x[1]]))
    lam = fem.Function(compat.dg0_space(msh), name="colour")
    out = compat.XDMFWriter(comm, path, msh)
    out.write([u, lam], 0.0)
    out.write([u, lam], 1.0)
    out.close()
    comm.barrier()
    text = Path(path).read_text()
    assert "velocity" in text and "colour" in text


def test_facet_vertex_coordinates_of_no_facets():
    """A rank without wall facets asks for none (dolfinx 0.9 divides by zero there)."""
    msh = mesh.create_unit_square(MPI.COMM_WORLD, 2, 2)
    assert compat.facet_vertex_coordinates(msh, np.zeros(0, np.int32)).shape == (0, 2, 3)


def test_shared_csr_matrix_is_the_petsc_assembly():
    """compat.SharedCSRMatrix (the projection's momentum matrix on one rank): the PETSc
    matrix shares dolfinx's CSR values, equal to PETSc's own assembly of the form, also
    after the coefficient changed and the form was assembled again."""
    import ufl
    from dolfinx import fem
    from dolfinx.mesh import create_unit_square
    from mpi4py import MPI
    mesh = create_unit_square(MPI.COMM_SELF, 6, 5)
    V = compat.scalar_space(mesh, 2)
    w = fem.Function(compat.vector_space(mesh, 2))
    w.x.array[:] = np.linspace(-1.0, 2.0, len(w.x.array))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    form = fem.form((3.0 * u * v + ufl.dot(w, ufl.grad(u)) * v) * ufl.dx)
    shared = compat.SharedCSRMatrix(form)
    for _ in range(2):
        shared.assemble()
        ref = compat.create_matrix(form)
        compat.assemble_matrix(ref, form)
        ref.assemble()
        x = ref.createVecRight()
        x.array[:] = np.cos(np.arange(x.getSize()))
        y, z = x.duplicate(), x.duplicate()
        ref.mult(x, y)
        shared.A.mult(x, z)
        assert y.norm() > 0.1 and (z - y).norm() <= 1e-14 * y.norm()
        w.x.array[:] *= -2.0
