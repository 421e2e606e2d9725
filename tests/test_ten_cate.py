"""The ten Cate et al. (2002) sphere (demos/settling-ten-cate.toml, experiment E4): a
nylon sphere (d 15 mm, rho 1120) settling onto the floor of a closed 100 x 100 x 160 mm
box in oil (rho_f 960, mu 0.058 Pa s), against the measured v(t) (peak -12.3 cm/s).

The quantities of fdfem.coupling.settling_quantities on made-up series; the capsule
refinement of the box builder (option (c) of issue 9); the dynamic viscosity of the
other experiments (E1-E3); a coarse E4 run (d/3 near the path) that must settle, stop on
the floor without passing through it and reach v_peak within the tolerance of the
convergence table in docs/method.md, "ten Cate et al. (2002), E4"; and the shipped level
behind ``--runslow``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mpi4py import MPI

from fdfem.coupling.settling_quantities import (floor_settling_quantities, reference_series,
                                                rms_error_v, t_floor, v_peak)
from fdfem.scene.config import ConfigError
from fdfem.scene.schema import load_scene

SCENE = Path(__file__).resolve().parent.parent / "demos" / "settling-ten-cate.toml"
R = 0.0075
V_PEAK_EXP = -12.3                     # cm/s, ten Cate et al. (2002), E4
# the coarse E4 of the CI test: d/3 along the path (refine_h 5 mm), coarse h 16 mm
COARSE = ["mesh.h=0.016", "mesh.params.refine_h=0.005", "mesh.params.refine_radius=0.0125",
          "mesh.params.refine_distance=0.02", "time.dt=0.01", "time.t_end=1.75",
          "contact.collision_zone=0.0", "output.plots=false"]
COARSE_MESH = 532.5913479203086     # its node mark with gmsh 4.8 (tests/reference_mesh.py)


@pytest.mark.serial
def test_quantities_on_the_measured_series_itself():
    """A run that reproduces the measurement: rms_error_v 0, v_peak its minimum; a run
    1 cm/s faster everywhere: rms_error_v 1; t_floor where the gap meets the zone + d/100."""
    t_ref, v_ref, rho_f, mu = reference_series("ten_cate_2002_e4")
    assert (rho_f, mu) == (960.0, 0.058) and v_ref.min() == pytest.approx(-12.315)
    t = np.union1d(np.linspace(0.0, 1.2, 1201), t_ref[t_ref <= 1.2])   # exact at t_ref
    vz = np.interp(t, t_ref, v_ref) / 100.0
    assert rms_error_v(t, vz, t_ref, v_ref) == pytest.approx(0.0, abs=1e-9)
    assert rms_error_v(t, vz - 0.01, t_ref, v_ref) == pytest.approx(1.0, rel=1e-9)
    assert v_peak(vz) == pytest.approx(-12.315)
    gap = np.maximum(0.12 - 0.1 * t, 0.002)              # lands on a zone of 2 mm at 1.18 s
    assert t_floor(t, gap, 0.002, 2 * R) == pytest.approx((0.12 - 0.002 - 0.00015) / 0.1, abs=1e-6)
    series = {"t": t, "v_z": vz, "gap_walls": gap}
    q = floor_settling_quantities(series, R, 0.002, "ten_cate_2002_e4", 960.0, 0.058)
    assert q["rms_error_v"] == pytest.approx(0.0, abs=1e-9)
    # another fluid (E1): the E4 series is not its reference, no rms_error_v
    q1 = floor_settling_quantities(series, R, 0.002, "ten_cate_2002_e4", 970.0, 0.373)
    assert set(q1) == {"v_peak", "t_floor"}


@pytest.mark.serial
def test_settling_velocity_plot(tmp_path):
    """settling_velocity.png of the run folder: v_z(t) over the measured points."""
    from fdfem.coupling.settling_quantities import plot_settling_velocity
    t = np.linspace(0.0, 1.2, 121)
    plot_settling_velocity(tmp_path / "v.png", {"t": t, "v_z": -0.12 * (1 - np.exp(-t / 0.2))},
                           "ten_cate_2002_e4", "test")
    assert (tmp_path / "v.png").stat().st_size > 10_000


@pytest.mark.serial
def test_the_other_experiments_by_dynamic_viscosity():
    """E1-E3 (ten Cate 2002, Table 1: rho_f, mu = 970, 0.373; 965, 0.212; 962, 0.113) are
    the scene with --set fluid.density=... fluid.dynamic_viscosity=...; nu = mu / rho;
    a kinematic viscosity on top is a one-line error."""
    e4 = load_scene(SCENE)
    assert e4.fluid.viscosity == pytest.approx(0.058 / 960.0, rel=1e-12)
    for rho, mu in ((970.0, 0.373), (965.0, 0.212), (962.0, 0.113)):
        s = load_scene(SCENE, [f"fluid.density={rho}", f"fluid.dynamic_viscosity={mu}"])
        assert s.fluid.viscosity == pytest.approx(mu / rho, rel=1e-12)
    with pytest.raises(ConfigError, match="both given"):
        load_scene(SCENE, ["fluid.viscosity=1e-4"])
    with pytest.raises(ConfigError, match="flow.reynolds"):
        load_scene(SCENE, ["flow.reynolds=30"])


@pytest.mark.serial
def test_the_capsule_refines_the_whole_path_and_only_it():
    """refine_end: cells of refine_h along the segment from the release point to the
    floor (top, middle, bottom), the coarse h away from it; the ball without it."""
    from fdfem import compat
    from fdfem.meshing import build_mesh
    scene = load_scene(SCENE, ["mesh.h=0.02", "mesh.params.refine_h=0.005",
                               "mesh.params.refine_radius=0.01"])
    md = build_mesh(scene.mesh)
    x = compat.cell_vertex_coordinates(md.mesh, include_ghosts=False)
    centre = x.mean(axis=1)
    edge = np.max([np.linalg.norm(x[:, i] - x[:, j], axis=1)
                   for i in range(4) for j in range(i + 1, 4)], axis=0)
    r = np.hypot(centre[:, 0] - 0.05, centre[:, 1] - 0.05)
    for z in (0.12, 0.07, 0.01):
        near = (r < 0.006) & (np.abs(centre[:, 2] - z) < 0.004)
        assert near.any() and np.median(edge[near]) < 2.0 * 0.005, z
    far = (r > 0.04) & (centre[:, 2] > 0.03) & (centre[:, 2] < 0.13)
    assert np.median(edge[far]) > 0.6 * 0.02
    ball = load_scene(SCENE, ["mesh.h=0.02", "mesh.params.refine_h=0.005",
                              "mesh.params.refine_radius=0.01", "mesh.params.refine_end=[]"])
    assert build_mesh(ball.mesh).mesh.topology.index_map(3).size_global < \
        md.mesh.topology.index_map(3).size_global / 2


def _run(overrides, out):
    from fdfem.simulation.runner import run_scene
    return run_scene(load_scene(SCENE, overrides), out, progress=False)


def test_coarse_sphere_settles_onto_the_floor(shared_tmp_path):
    """d/3 along the path, dt 0.01 s (33k dofs, 175 steps, 45 s CPU): the sphere falls on
    the axis, lands (t_floor) and stays on the floor without passing through it.  v_peak:
    this level gave -10.12 cm/s (-17.8 % of the experiment's -12.3; the table in
    docs/method.md, "ten Cate et al. (2002), E4": the error falls with the cells per
    diameter, -13.4 % at d/4);
    the test holds it within 3 % of that (serial and 2 ranks agree to far less) on the
    mesh that gave it (gmsh 4.8), within 10 % on another generator's (gmsh 4.13:
    -10.93), and the level within 20 % of the experiment."""
    from fdfem.meshing import build_mesh
    from reference_mesh import is_reference
    out = shared_tmp_path / "coarse"
    s = _run(COARSE, out)
    q = s["quantities"]
    assert s["status"] == "completed"
    # on gmsh 4.13's mesh (Debian 13) this level gave v_peak -10.93, rms_error_v 3.79,
    # t_floor 1.478 and a rebound of 1.51 mm: the reference mesh's bands (gmsh 4.8) are
    # widened there
    mesh = build_mesh(load_scene(SCENE, COARSE).mesh).mesh
    ours = is_reference(mesh, COARSE_MESH)
    assert q["v_peak"] == pytest.approx(-10.12, rel=0.03 if ours else 0.10)
    assert q["v_peak"] == pytest.approx(V_PEAK_EXP, rel=0.20)
    assert q["rms_error_v"] == pytest.approx(3.35, rel=0.1 if ours else 0.2)
    # measured 1.570 s (experiment ~1.15); 1.479 s without the pressure-force change
    # (immersed.pressure_increment = false): the squeeze flow under the sphere is a stiff
    # drag, which that change makes answer one step earlier, so the sphere slows sooner.
    # The landing is at a bifurcation: a near-touch at 1.48 s and a rebound, or none.
    # Serially the reference mesh gives none (t_floor 1.5694, 1.0 mm above the floor
    # after it); on gmsh 4.13's mesh it lands at 1.478 and rebounds 1.5 mm; on 2 ranks the
    # mesh partition differs from run to run (it is not deterministic: owned cells
    # 3537/3594, 3565/3566, 3636/3495 in builds of this mesh), the runs differ in the 5th
    # digit of v_peak, and some take the other branch (t_floor 1.4774, rebound 1.68 mm;
    # stop of 2026-12-24). The tight bands hold serially on the reference mesh.
    tight = ours and MPI.COMM_WORLD.size == 1
    assert (1.50 < q["t_floor"] < 1.65) if tight else (1.40 < q["t_floor"] < 1.70)
    assert q["min_wall_gap"] > -0.02 * 2 * R               # no tunnelling (measured +2e-5 m)
    rows = np.genfromtxt(out / "bodies.csv", delimiter=",", names=True)
    after = rows["t"] > q["t_floor"] + 0.02
    assert after.sum() >= 5
    # stays on the floor (1.0 mm; the other branch rebounds 1.5-1.7 mm)
    assert rows["gap_walls"][after].max() < (0.1 if tight else 0.2) * 2 * R
    assert q["body_z"] == pytest.approx(R, abs=0.001)
    assert abs(q["body_x"] - 0.05) < 0.003 and abs(q["body_y"] - 0.05) < 0.003


@pytest.mark.slow
def test_shipped_level_against_the_experiment(shared_tmp_path):
    """The scene as shipped (d/10, make validate; ~57 min CPU): v_peak -11.93 cm/s
    measured (-3.0 % of -12.3; d/8 -4.5 %, docs/method.md, "ten Cate et al. (2002), E4"),
    so within 4 % here; rms 0.46 cm/s; it lands at 1.187 s without passing through the
    floor."""
    s = _run([], shared_tmp_path / "shipped")
    q = s["quantities"]
    assert q["v_peak"] == pytest.approx(V_PEAK_EXP, rel=0.04)
    assert q["rms_error_v"] < 0.7                       # measured 0.46
    assert 1.1 < q["t_floor"] < 1.25                    # measured 1.187
    assert q["min_wall_gap"] > -0.02 * 2 * R
