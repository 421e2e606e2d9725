"""The immersed forcing in the projection scheme: eq. (7) must be taken from the
tentative velocity u*, on which the forcing acted (fluid.ProjectionSolver.forced_velocity).

The end-of-step velocity u = u* - dt/a0 grad(phi) enters eq. (7) multiplied by gamma/dt:
with it the DFG 2D-2 lift came out at Cl ~ 240 instead of 1.
"""
from __future__ import annotations

from pathlib import Path

from fdfem import compat
from fdfem.reference import benchmarks
from fdfem.scene.schema import load_scene
from fdfem.simulation import Simulation

DEMOS = Path(__file__).resolve().parent.parent / "demos"


def test_dfg_2d_1_immersed_marched_by_the_projection_scheme():
    """D/10, marched to t = 4 (Courant 0.6): Cd 5.5771 (-0.04 %) against the refined
    5.5795, as the steady immersed solve at this level (-0.013 %)."""
    scene = load_scene(DEMOS / "dfg-2d-1-immersed.toml",
                       ["mesh.params.refine_h=0.01", "time.scheme='projection'",
                        "time.dt=0.02", "time.t_end=4.0"])
    summary = Simulation(scene).run(progress=False)
    q = summary["quantities"]
    ref = benchmarks()["dfg_cylinder"]["2D-1"]["refined"]["Cd"]
    assert abs(q["Cd"] / ref - 1) < 0.005, q["Cd"]
    assert abs(q["Cl"]) < 0.1, q["Cl"]                   # O(1e-2); garbage would be O(1e2)
    assert q["ib_residual"] < 0.05 * 0.3, q["ib_residual"]


def test_stalled_momentum_solve_falls_back_to_lu():
    """A Krylov momentum solve that fails (here: forced by max_it = 1) is redone by LU
    and the run goes on with the same answer (to the Krylov tolerance)."""
    import numpy as np
    from petsc4py import PETSc

    sets = ["mesh.params.refine_h=0.01", "time.scheme='projection'", "time.dt=0.02",
            "time.t_end=0.1"]
    runs = []
    opts = PETSc.Options()
    for max_it in (None, 1):
        if max_it is not None:
            opts["fluid_momentum_ksp_max_it"] = max_it
        try:
            sim = Simulation(load_scene(DEMOS / "dfg-2d-1-immersed.toml", sets))
            sim.run(progress=False)
        finally:
            opts.delValue("fluid_momentum_ksp_max_it")
        # partition-independent results: two runs in one MPI job may partition differently
        runs.append((np.array(sim.series()["Cd"]), compat.petsc_vec(sim.solver.u).norm(),
                     sim.solver._ksp1.getType()))
    (cd_krylov, norm_krylov, kind_krylov), (cd_lu, norm_lu, kind_lu) = runs
    assert kind_krylov == "bcgs" and kind_lu == "preonly"
    assert np.allclose(cd_lu, cd_krylov, rtol=1e-5, atol=1e-8), (cd_lu, cd_krylov)
    assert abs(norm_lu / norm_krylov - 1) < 1e-6


class _BreakdownOnce:
    """A momentum KSP whose first BiCGStab solve reports divergence (reason -4, as
    BiCGStab did in the dense 50-disk cavity at t 1.97 s); everything else is the KSP's."""

    def __init__(self, ksp) -> None:
        self._ksp, self._fake, self.failed = ksp, False, 0

    def __getattr__(self, name):
        return getattr(self._ksp, name)

    def solve(self, b, x) -> None:
        self._ksp.solve(b, x)
        self._fake = self._ksp.getType() == "bcgs" and self.failed == 0
        self.failed += self._fake

    def getConvergedReason(self) -> int:
        return -4 if self._fake else self._ksp.getConvergedReason()


def test_a_diverging_bicgstab_momentum_solve_goes_on_with_gmres():
    """The solve is redone with GMRES and the same ILU (whose residual cannot grow), GMRES
    stays for the following steps (not LU), and the answer is the Krylov one.  In the dense
    50-disk cavity this replaced the LU fallback from t = 1.97 s (GMRES converged)."""
    import numpy as np

    sets = ["mesh.params.refine_h=0.01", "time.scheme='projection'", "time.dt=0.02",
            "time.t_end=0.1"]
    runs = []
    for flaky in (False, True):
        sim = Simulation(load_scene(DEMOS / "dfg-2d-1-immersed.toml", sets))
        if flaky:
            for system in sim.solver._momentum:
                system.ksp = _BreakdownOnce(system.ksp)
        sim.run(progress=False)
        runs.append((np.array(sim.series()["Cd"]), [s.ksp.getType() for s in sim.solver._momentum]))
    (cd_bcgs, kinds_bcgs), (cd_gmres, kinds_gmres) = runs
    assert set(kinds_bcgs) == {"bcgs"} and set(kinds_gmres) == {"gmres"}
    # two Krylov methods at rtol 1e-8 through the start-up transient: measured 2.6e-5
    assert np.allclose(cd_gmres, cd_bcgs, rtol=1e-4, atol=1e-8), (cd_gmres, cd_bcgs)
