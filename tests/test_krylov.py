"""The Krylov path of the monolithic BDF2 scheme (``numerics.linear_solver = "krylov"``):
both Schur approximations give LU's forces, the preconditioner re-use rule, iteration
counts that do not grow much as h is halved, and its options from ``[petsc.fluid_coupled_]``."""
from pathlib import Path

import numpy as np
import pytest

from fdfem.fluid import make_fluid_solver
from fdfem.fluid.diagnostics import FlowMonitor
from fdfem.meshing import build_mesh
from fdfem.scene.config import ConfigError
from fdfem.scene.schema import load_scene

DEMOS = Path(__file__).resolve().parents[1] / "demos"
P = "petsc.fluid_coupled_"


def _dfg2(linear_solver: str, extra=(), h: float = 0.1, steps: int = 12, rtol: float = 1e-10):
    """Coarse kick-started DFG 2D-2 (Cl up to 1.2 in 12 steps): the solver and its Cd, Cl,
    delta_p series."""
    scene = load_scene(DEMOS / "dfg-2d-2.toml", [
        f"mesh.h={h}", f"mesh.params={{h_cylinder = {h / 5}, order = 2}}", "time.dt=0.01",
        "time.t_end=0.2", f"numerics.rtol={rtol}", f"numerics.linear_solver='{linear_solver}'",
        *extra])
    md = build_mesh(scene.mesh)
    solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene)
    monitor = FlowMonitor(solver, scene, md.facet_tags, md.groups)
    for _ in range(steps):
        solver.step()
        monitor.record(solver.t)
    series = monitor.series()
    return solver, np.array([series["Cd"], series["Cl"], series["delta_p"]])


@pytest.fixture(scope="module")
def lu_forces():
    return _dfg2("mumps")[1]


@pytest.mark.parametrize("schur", ["selfp", "cahouet_chabard"])
def test_both_schur_approximations_give_the_lu_forces(lu_forces, schur):
    """rtol 1e-10: Cd, Cl, delta_p equal LU's to 1e-6 of their size (measured 2.5e-8), the
    preconditioner set up on steps 1-3 and then once per 10 steps."""
    solver, krylov = _dfg2("krylov", [f"{P}.fdfem_schur='{schur}'"])
    assert solver._ksp.getType() == "gmres" and solver._ksp.getPC().getType() == "fieldsplit"
    assert solver.krylov.schur == schur and solver.iterations > 0
    pc_type = solver._ksp.getPC().getFieldSplitSubKSP()[1].getPC().getType()
    assert pc_type == ("python" if schur == "cahouet_chabard" else "hypre")
    scale = np.abs(lu_forces).max(axis=1, keepdims=True)
    assert np.all(np.abs(krylov - lu_forces) <= 1e-6 * scale), np.abs(krylov - lu_forces).max(axis=1)
    assert 3 <= solver.krylov.setups <= 4, solver.krylov.history


def test_preconditioner_reuse_rule():
    """fdfem_pc_reuse = 1 sets up every step; a growth factor below 1 rebuilds as soon as
    one re-used solve is not faster than the first; the default keeps it for 10 steps."""
    every, _ = _dfg2("krylov", [f"{P}.fdfem_pc_reuse=1"], steps=6, rtol=1e-8)
    assert every.krylov.setups == 6
    eager, _ = _dfg2("krylov", [f"{P}.fdfem_pc_rebuild_growth=0.01"], steps=8, rtol=1e-8)
    # steps 1-3 set up; then each rebuild is followed by one re-used solve that triggers the next
    assert eager.krylov.setups == 3 + 2, eager.krylov.history


def test_iterations_do_not_grow_much_as_h_is_halved():
    """GMRES iterations per step (steps 4-12, past the start) at h and h/2, dt 0.0025:
    measured 7.4 -> 9.0 (selfp, block-Jacobi ILU(0) on F; 6.3 -> 7.0 with an exact F, so
    most of the growth is the Schur approximation's, which leaves out convection)."""
    means = []
    for h in (0.1, 0.05):
        solver, _ = _dfg2("krylov", ["time.dt=0.0025"], h=h, rtol=1e-8)
        means.append(np.mean(solver.krylov.history[3:]))
    assert means[1] <= 1.4 * means[0], means


def test_options_from_the_scene(lu_forces):
    """The Cahouet--Chabard sub-solves take ``fieldsplit_p_laplace_`` options; an unknown
    Schur approximation is a ConfigError naming the choices."""
    solver, _ = _dfg2("krylov", [f"{P}.fdfem_schur='cahouet_chabard'",
                                 f"{P}.fieldsplit_p_laplace_pc_type='gamg'"], steps=1)
    assert solver.krylov.cahouet_chabard.laplace.getPC().getType() == "gamg"
    with pytest.raises(ConfigError, match="cahouet_chabard"):
        _dfg2("krylov", [f"{P}.fdfem_schur='pcd'"], steps=1)
