"""The quadrature of the per-step forms (``numerics.quadrature``, fdfem.fluid.quadrature):
the straight cell's degree by default, UFL's geometry-inflated one on request.  On the
curved DFG mesh the two differ by far less than the discretisation error; on a mesh of
straight cells they are the same computation."""
from __future__ import annotations

from pathlib import Path

import pytest
import ufl
from mpi4py import MPI
from dolfinx import fem

from fdfem import compat
from fdfem.fluid.quadrature import per_step_form
from fdfem.meshing import build_mesh
from fdfem.scene.schema import load_scene
from fdfem.simulation import Simulation
from reference_mesh import tolerance
from test_projection_speedup import DFG_COARSE, REF_MESH

DEMOS = Path(__file__).resolve().parents[1] / "demos"
# the coarse kick-started start of test_projection_speedup, at the default quadrature
COARSE = [s for s in DFG_COARSE if not s.startswith("numerics.quadrature")]


def _convection(order: int) -> tuple[ufl.Form, fem.Function]:
    """u*.grad(u) v + nu grad u.grad v on the coarse DFG mesh of geometry order ``order``."""
    scene = load_scene(DEMOS / "dfg-2d-2.toml", COARSE + [f"mesh.params.order={order}"])
    mesh = build_mesh(scene.mesh).mesh
    Vs = compat.scalar_space(mesh, 2)
    w = fem.Function(compat.vector_space(mesh, 2))
    u, v = ufl.TrialFunction(Vs), ufl.TestFunction(Vs)
    form = (ufl.dot(w, ufl.grad(u)) * v + 1e-3 * ufl.inner(ufl.grad(u), ufl.grad(v))) * ufl.dx
    return form, fem.Function(Vs)


def _degrees(form: ufl.Form) -> list[int]:
    return sorted(i.metadata()["quadrature_degree"] for i in form.integrals())


def test_the_per_step_forms_get_the_straight_cells_degree():
    """P2 convection: 5 (UFL's estimate on the curved cells is 7); a P2 weight times u v:
    6, as its own integral; a degree the form names is kept; "geometry" leaves the form
    as it is."""
    form, weight = _convection(order=2)
    assert _degrees(per_step_form(form, "polynomial")) == [5]
    u, v = form.arguments()[1], form.arguments()[0]
    weighted = form + weight * u * v * ufl.dx
    assert _degrees(per_step_form(weighted, "polynomial")) == [5, 6]
    named = form + u * v * ufl.dx(metadata={"quadrature_degree": 2})
    assert _degrees(per_step_form(named, "polynomial")) == [2, 5]
    assert per_step_form(form, "geometry") is form
    assert per_step_form(None, "polynomial") is None


def _series(sets: list[str]) -> dict:
    sim = Simulation(load_scene(DEMOS / "dfg-2d-2.toml", COARSE + sets))
    sim.run(progress=False)
    s = sim.series()
    return {"Cd": s["Cd"][-1], "Cl": s["Cl"][-1], "u": compat.petsc_vec(sim.solver.u).norm(),
            "mesh": sim.solver.mesh}


@pytest.mark.parametrize("scheme", ["projection", "coupled"])
def test_curved_mesh_the_quadrature_changes_the_flow_by_little(scheme):
    """60 steps of the coarse kick-started DFG 2D-2 on its curved mesh: the default and the
    geometry quadrature agree in Cd and Cl to 2e-5 (measured 2.3e-6 in Cl with the
    projection; the level-1 errors against the refined values are 7e-4 to 1e-2), but
    not to round-off: the option reaches the forms of both schemes."""
    sets = [f"time.scheme='{scheme}'"]
    poly, geom = _series(sets), _series(sets + ["numerics.quadrature='geometry'"])
    for key in ("Cd", "Cl"):
        rel = abs(poly[key] - geom[key]) / abs(geom[key])
        assert rel < 2e-5, (key, poly[key], geom[key])
    assert abs(poly["Cl"] - geom["Cl"]) > 1e-12 * abs(geom["Cl"])


def test_straight_mesh_both_quadratures_are_the_same_computation():
    """With straight cells (geometry order 1) the straight cell's degree is UFL's: the two
    choices give the same flow, serially to the last bit.  On several ranks a second
    mesh built in one process is distributed differently (two runs of the same scene
    differ by 2e-8 in Cd and up to 1.4e-7 in Cl on 2 ranks), so there they agree to 1e-6."""
    sets = ["mesh.params.order=1", "time.t_end=0.05"]
    poly, geom = _series(sets), _series(sets + ["numerics.quadrature='geometry'"])
    rtol = 0.0 if MPI.COMM_WORLD.size == 1 else 1e-6
    for key in ("Cd", "Cl", "u"):
        assert abs(poly[key] - geom[key]) <= rtol * abs(geom[key]), (key, poly[key], geom[key])


def test_the_default_keeps_the_as_before_figures():
    """The coarse start's figures of tests/test_projection_speedup.py (computed with the
    geometry's degree) hold with the default to 1e-5 (on the reference mesh)."""
    poly = _series([])
    tol = tolerance(poly["mesh"], REF_MESH["dfg-2d-2"], 1e-5, 1e-2)   # another generator: the spread of meshes
    assert abs(poly["Cd"] / 3.2921575227408177 - 1) < tol, poly["Cd"]
    assert abs(poly["Cl"] / 0.30903287059860957 - 1) < tol, poly["Cl"]
