"""The dolfinx-version layer: shapes that callers rely on."""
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
