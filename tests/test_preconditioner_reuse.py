"""Step 1's ILU kept over steps (fdfem.fluid.projection: PRECONDITIONER_AGE): refreshed
every 10 steps or when the iterations grow, never for a direct factor or with a forcing,
and refreshed before any fallback when a kept one makes a solve fail."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from petsc4py import PETSc

from fdfem import compat
from fdfem.fluid import make_fluid_solver
from fdfem.fluid.projection import PRECONDITIONER_AGE, _ComponentSystem
from fdfem.meshing import build_mesh
from fdfem.scene.schema import load_scene

from test_projection_speedup import DFG_COARSE

DEMOS = Path(__file__).resolve().parents[1] / "demos"
# the coarse kick-started start of test_projection_speedup, at the default quadrature
COARSE = [s for s in DFG_COARSE if not s.startswith("numerics.quadrature")]


def _solver(age: int):
    scene = load_scene(DEMOS / "dfg-2d-2.toml", COARSE)
    md = build_mesh(scene.mesh)
    solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene)
    solver.preconditioner_age = age
    return solver


def test_the_refresh_rule():
    """Kept while younger than max_age, the last step needs at most one iteration more
    than the step after the refresh, and a0/dt stay the same."""
    ksp = PETSc.KSP().create(PETSc.COMM_SELF)
    system = _ComponentSystem(None, None, ksp)
    bdf2 = (1.5, 0.005)
    assert not system.keep_preconditioner(10, (1.0, 0.005))              # the first step
    assert not system.keep_preconditioner(10, bdf2) and system.age == 1  # BDF1 -> BDF2
    system.fresh = system.last = 8
    kept = [system.keep_preconditioner(10, bdf2) for _ in range(12)]
    assert kept == [True] * 9 + [False] + [True] * 2                   # ages 2..10, then 1
    system.last = 9
    assert system.keep_preconditioner(10, bdf2)
    system.last = 10
    assert not system.keep_preconditioner(10, bdf2) and system.age == 1
    assert not system.keep_preconditioner(10, (1.5, 0.0025))             # another dt
    assert not system.keep_preconditioner(1, bdf2) and not system.keep_preconditioner(1, bdf2)


def test_kept_ilu_gives_the_flow_of_a_fresh_one():
    """40 steps of the coarse DFG 2D-2 (its kick-start, the cylinder spun back and forth:
    the matrix's fastest change): with the ILU kept |u| and |p| are those of an ILU per step
    to 1e-7 (the solves' rtol is 1e-8), at no more than 1.5 iterations more a solve on
    average: the refresh rule lets a kept ILU need one more than the fresh one before it is
    refreshed.  Measured (fresh -> kept, 80 solves): 488 -> 534 serial, 457 -> 512 and, on
    the CI machine, 459 -> 529 on 2 ranks; without the rule (kept 40 steps whatever the
    iterations) 1921 and 4080."""
    runs = {}
    steps = 40
    for age in (1, PRECONDITIONER_AGE):
        solver = _solver(age)
        for _ in range(steps):
            solver.step()
        runs[age] = (compat.petsc_vec(solver.u).norm(), compat.petsc_vec(solver.p).norm(),
                     solver.iterations["momentum"])
    solves = steps * len(solver._b1)      # one solve a velocity component a step
    # norms: a second solver built in one process may be distributed differently
    (u1, p1, it1), (u2, p2, it2) = runs[1], runs[PRECONDITIONER_AGE]
    assert abs(u2 - u1) < 1e-7 * u1 and abs(p2 - p1) < 1e-7 * p1, (u1, u2, p1, p2)
    assert it2 - it1 <= 1.5 * solves, (it1, it2, solves)


def test_a_kept_ilu_that_fails_is_refreshed_before_any_fallback():
    """A kept ILU of A used for A + 1e4 I fails within 5 iterations; the solve refreshes
    it (the fresh ILU of that diagonally dominant matrix converges) and stays BiCGStab."""
    solver = _solver(PRECONDITIONER_AGE)
    solver.step()
    system = solver._momentum[0]
    ksp, A = system.ksp, system.A
    ksp.setTolerances(max_it=5)
    ksp.getPC().setReusePreconditioner(True)
    A.shift(1e4)                          # the kept factor is of A, not of A + 1e4 I
    ksp.setOperators(A)
    system.age = 3
    b = solver._b1[0]
    x = solver._ut[0]
    x.x.array[:] = 0.0
    solver._solve(ksp, b, x, "momentum", system)
    assert ksp.getConvergedReason() > 0 and ksp.getType() == "bcgs"
    assert system.age == 1
    r = b.duplicate()
    A.mult(compat.petsc_vec(x), r)
    r.axpy(-1.0, b)
    assert r.norm() < 1e-6 * b.norm()
    assert np.isfinite(x.x.array).all()
