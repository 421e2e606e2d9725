"""The projection step solved component by component (issue 11, part 3): the same
linear systems and the same figures as the vector-valued implementation it replaced.

The reference figures were computed by fdfem at d65ca6b (steps 1 and 3 on the vector
space V, every right-hand side assembled from its form, AMG-CG for the pressure), serial;
2 ranks gave the same to 1e-7 (Krylov tolerance 1e-8, 3D 1e-6).
"""
from pathlib import Path

import numpy as np
import pytest
import ufl
from dolfinx import fem
from petsc4py import PETSc

from fdfem import compat
from fdfem.fluid.linear_solvers import assemble_rhs
from fdfem.scene.schema import load_scene
from fdfem.simulation import Simulation
from reference_mesh import tolerance

DEMOS = Path(__file__).resolve().parents[1] / "demos"
# the vector implementation's quadrature: UFL's degree with the curved geometry's added
# (the default since is the straight cell's: tests/test_quadrature.py)
DFG_COARSE = ["time.scheme='projection'", "mesh.h=0.04", "mesh.params.h_cylinder=0.006",
              "time.dt=0.005", "time.t_end=0.3", "analysis.start=0.0",
              "numerics.quadrature='geometry'"]
# the vector implementation had no pressure-force change for free bodies (issue 8): off here
DISK_COARSE = ["time.scheme='projection'", "mesh.h=0.0625", "time.dt=0.005", "time.t_end=0.15",
               "immersed.pressure_increment=false"]
DFG3D_COARSE = ["mesh.h=0.12", "mesh.params.h_cylinder=0.03", "time.t_end=0.5"]
REF_3D = {"Cd": 6.122214774473767, "u": 15.78568132025839, "p": 2.1065945547594467}
# The meshes the figures were computed on (gmsh 4.8, Debian 12: tests/reference_mesh.py).
# On another generator's mesh they can only agree to the spread between meshes of one
# size (measured with gmsh 4.13: 0.7 % for the coarse 3D drag, 6e-6 for the 2D one, 1e-4
# for the slip floor's |u|).
REF_MESH = {"dfg-2d-2": 5145.015272924391, "dfg-3d-1z": 1708.2927363792894,
            "slip": 541.441902202967}
OTHER_MESH_RTOL = 1e-2


def _rtol(mesh, key: str, rtol: float) -> float:
    """``rtol`` on the mesh of the reference figures, OTHER_MESH_RTOL on another one."""
    return tolerance(mesh, REF_MESH[key], rtol, OTHER_MESH_RTOL)


def _run(scene: str, sets: list[str]) -> Simulation:
    sim = Simulation(load_scene(DEMOS / scene, sets))
    sim.summary = sim.run(progress=False)
    return sim


def _lu(comm, A: PETSc.Mat) -> PETSc.KSP:
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    return ksp


def _vector_solution(solver, a, L, bcs) -> fem.Function:
    """The solution of the vector-valued system (a, L) with the V conditions ``bcs``, by LU."""
    a, L = fem.form(a), fem.form(L)
    A = compat.assemble_matrix(a, bcs=bcs)
    A.assemble()
    b = compat.create_vector(L)
    assemble_rhs(b, L, a, bcs)
    x = fem.Function(solver.V)
    _lu(solver.comm, A).solve(b, compat.petsc_vec(x))
    x.x.scatter_forward()
    return x


def _component_solutions(solver, systems, b) -> list[np.ndarray]:
    out = []
    for system, b_i in zip(systems, b):
        x = fem.Function(solver.Vs)
        _lu(solver.comm, system.A).solve(b_i, compat.petsc_vec(x))
        x.x.scatter_forward()
        out.append(x.x.array.copy())
    return out


@pytest.mark.parametrize("scene, sets", [
    ("dfg-2d-2.toml", DFG_COARSE[:4] + ["time.t_end=0.05"]),
    ("settling-disk.toml", DISK_COARSE[:3] + ["time.t_end=0.03"])])
def test_component_systems_are_the_vector_systems(scene, sets):
    """Steps 1 and 3 at the last step's state, solved exactly: the components of the
    vector-valued systems (forms on V, dolfinx lifting) equal the scalar systems'
    solutions (products of fixed matrices, lifting from the unconstrained matrix) to
    1e-10.  Would fail for a term that couples the components (e.g. a symmetric-gradient
    viscosity), for a wrong lifting or a wrong forcing component.  The disk has the
    immersed forcing: one matrix per component; the DFG channel shares one."""
    sim = _run(scene, sets)
    s = sim.solver
    assert (len({id(m) for m in s._momentum}) == 1) == (s.forcing is None)
    u, v = ufl.TrialFunction(s.V), ufl.TestFunction(s.V)
    a0, a1, a2 = s.bdf
    a, extra = s._momentum_forms(u, v)
    L = (-ufl.inner((a1 * s.u_n + a2 * s.u_nn) / s.dt, v) + s.p * ufl.div(v)) * ufl.dx
    if extra is not None:
        L += extra
    reference = _vector_solution(s, a, L, s.bcs)
    for i in range(len(s._maps)):
        s._momentum_rhs(i)
    s._momentum_matrices()
    for i in range(len(s._maps)):
        compat.set_bc(s._b1[i], s._component_bcs[i])
    scale = np.abs(reference.x.array).max()
    for m, x in zip(s._maps, _component_solutions(s, s._momentum, s._b1)):
        assert np.abs(x - reference.x.array[m]).max() < 1e-10 * scale
    # 3. the correction from the current u~ and phi
    L3 = (ufl.inner(s.u_tent, v) - (s.dt / a0) * ufl.inner(ufl.grad(s.phi), v)) * ufl.dx
    reference = _vector_solution(s, ufl.inner(u, v) * ufl.dx, L3, s.bcs)
    for i in range(len(s._maps)):
        s._ut[i].x.array[:] = s.u_tent.x.array[s._maps[i]]
        s._correction_rhs(i)
    scale = np.abs(reference.x.array).max()
    for m, x in zip(s._maps, _component_solutions(s, s._correction, s._b3)):
        assert np.abs(x - reference.x.array[m]).max() < 1e-10 * scale


def _close(value: float, reference: float, rtol: float) -> bool:
    return abs(value - reference) <= rtol * abs(reference)


def test_dfg_2d_2_start_as_before():
    """60 steps of the kick-started DFG 2D-2 (coarse): Cd, Cl and the norms of u and p at
    t = 0.3 as the vector implementation (Cd 3.2921575, Cl 0.3090329; measured
    differences 3e-8 and 3e-7)."""
    sim = _run("dfg-2d-2.toml", DFG_COARSE)
    s = sim.series()
    tol = lambda rtol: _rtol(sim.solver.mesh, "dfg-2d-2", rtol)  # noqa: E731
    assert _close(s["Cd"][-1], 3.2921575227408177, tol(2e-6)), s["Cd"][-1]
    assert _close(s["Cl"][-1], 0.30903287059860957, tol(2e-6)), s["Cl"][-1]
    assert _close(compat.petsc_vec(sim.solver.u).norm(), 72.99231835298094, tol(1e-7))
    assert _close(compat.petsc_vec(sim.solver.p).norm(), 16.834994088368738, tol(1e-6))


def test_immersed_settling_disk_as_before():
    """The immersed disk (forcing in step 1, closed box: pressure null space) after 30
    steps: position, velocity and Re_max as the vector implementation (differences
    measured 1e-7)."""
    q = _run("settling-disk.toml", DISK_COARSE).summary["quantities"]
    assert _close(q["body_y"], 3.5577860377237758, 1e-7), q["body_y"]
    assert _close(q["body_vy"], -5.169102888073169, 2e-6), q["body_vy"]
    assert _close(q["Re_max"], 12.922757220184181, 2e-6), q["Re_max"]
    assert abs(q["body_x"] - 1.0) < 1e-6


def test_dfg_3d_1z_coarse_as_before():
    """Five steps of the 3D channel (coarse, 18k dofs, Krylov rtol 1e-6): the drag and the
    norms of u and p as the vector implementation."""
    sim = _run("dfg-3d-1z.toml", DFG3D_COARSE)
    s = sim.series()
    tol = lambda rtol: _rtol(sim.solver.mesh, "dfg-3d-1z", rtol)  # noqa: E731
    assert _close(s["Cd"][-1], REF_3D["Cd"], tol(1e-5)), s["Cd"][-1]
    assert _close(compat.petsc_vec(sim.solver.u).norm(), REF_3D["u"], tol(1e-6))
    assert _close(compat.petsc_vec(sim.solver.p).norm(), REF_3D["p"], tol(1e-5))


def test_slip_wall_gives_one_system_per_component_and_the_old_flow():
    """A slip floor constrains u_y alone: the components have different Dirichlet dofs and
    get a matrix each; 10 steps give the norms of the vector implementation."""
    from fdfem.fluid import make_fluid_solver
    from fdfem.meshing import build_mesh
    from fdfem.scene.schema import scene_from_dict

    scene = scene_from_dict({
        "mesh": {"builder": "rectangle", "h": 0.1, "params": {"size": [2.0, 1.0]}},
        "fluid": {"viscosity": 0.01},
        "boundaries": {"left": {"type": "inflow", "velocity": ["1 + 0.2*y*(1-y)", "0.1*sin(3*y)"]},
                       "right": {"type": "outflow"}, "bottom": {"type": "slip"},
                       "top": {"type": "wall"}},
        "time": {"scheme": "projection", "dt": 0.02, "t_end": 0.2}})
    md = build_mesh(scene.mesh)
    solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene)
    assert not solver._same_dofs and solver._momentum[0] is not solver._momentum[1]
    for _ in range(10):
        solver.step()
    assert _close(compat.petsc_vec(solver.u).norm(), 33.33448839657012, _rtol(md.mesh, "slip", 1e-7))
    assert _close(compat.petsc_vec(solver.p).norm(), 3.4788476472834, _rtol(md.mesh, "slip", 1e-6))


def _amg_cg(comm, A: PETSc.Mat) -> PETSc.KSP:
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("cg")
    ksp.setTolerances(rtol=1e-13, atol=1e-30, max_it=2000)
    ksp.getPC().setType("hypre")
    return ksp


@pytest.mark.parametrize("scene, sets", [
    ("dfg-2d-2.toml", DFG_COARSE[:4] + ["time.t_end=0.02"]),
    ("cavity-re100.toml", ["time.scheme='projection'", "mesh.h=0.05", "time.dt=0.01",
                           "time.t_end=0.05"])])
def test_the_2d_pressure_step_is_one_iteration_around_a_whole_factor(scene, sets):
    """2D step 2: CG around a Cholesky factor of the whole Poisson matrix (on several
    ranks every rank holds it: PCREDUNDANT) converges in one iteration to the solution
    of AMG-CG at rtol 1e-13, to 1e-9 of its size.  The closed cavity's matrix is singular
    (the constants): there the factor's zero pivot is shifted, CG removes the null space
    and stops on the true residual, and the two solutions are compared without their
    means.  Fails for a stale or wrong factor, a lost null space or a partial matrix."""
    s = _run(scene, sets).solver
    ksp = s._ksp2
    assert ksp.getPC().getType() == ("redundant" if s.comm.size > 1 else "cholesky")
    closed = s._nullspace is not None
    assert closed == scene.startswith("cavity")
    b = s._b2.copy()
    if closed:
        s._nullspace.remove(b)
    x, ref = b.duplicate(), b.duplicate()
    x.set(0.0)
    ref.set(0.0)
    ksp.solve(b, x)
    assert ksp.getConvergedReason() > 0 and ksp.getIterationNumber() <= 2
    amg = _amg_cg(s.comm, s._A2)
    amg.solve(b, ref)
    assert amg.getConvergedReason() > 0
    if closed:
        for v in (x, ref):
            v.shift(-v.sum() / v.getSize())
    assert ref.norm() > 0
    assert (x - ref).norm() <= 1e-9 * ref.norm()
