"""Solver choices of the scene and PETSc options from ``[petsc.PREFIX]`` tables (the Krylov
path of the coupled scheme against LU: tests/test_krylov.py)."""
import subprocess
import sys
from pathlib import Path

import pytest
from petsc4py import PETSc

from fdfem.fluid import make_fluid_solver
from fdfem.meshing import build_mesh
from fdfem.scene.config import ConfigError
from fdfem.scene.schema import load_scene, scene_from_dict

DEMOS = Path(__file__).resolve().parents[1] / "demos"


def test_krylov_is_not_offered_for_the_steady_scheme():
    with pytest.raises(ConfigError, match="coupled"):
        load_scene(DEMOS / "cavity-re100.toml", ["numerics.linear_solver='krylov'"])


def test_superlu_dist_is_not_offered():
    """Debian's SuperLU_DIST has no MC64 row permutation: zero pivots on the saddle-point
    matrix (KSP reason -11, both schemes), so the choice is gone from the schema."""
    with pytest.raises(ConfigError, match="superlu_dist"):
        load_scene(DEMOS / "dfg-2d-1.toml", ["numerics.linear_solver='superlu_dist'"])


def _channel(scheme: str, petsc: dict, **numerics):
    return scene_from_dict({
        "mesh": {"builder": "channel", "h": 0.2, "params": {"length": 1.0, "height": 0.41}},
        "fluid": {"viscosity": 0.01},
        "boundaries": {"inlet": {"type": "inflow", "velocity": ["4*1.5*y*(0.41-y)/0.41**2", 0]},
                       "walls": {"type": "wall"}, "outlet": {"type": "outflow"}},
        "numerics": numerics, "petsc": petsc,
        "time": {"scheme": scheme, "dt": 0.02, "t_end": 1.0}})


def _solver(scene):
    md = build_mesh(scene.mesh)
    return make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene)


def test_scene_options_reach_the_solvers_and_do_not_leak():
    opts = PETSc.Options()
    projection = _solver(_channel("projection", {"fluid_momentum_": {"ksp_type": "gmres"},
                                                 "fluid_pressure_": {"ksp_max_it": 77}}))
    assert projection._ksp1.getType() == "gmres"
    assert projection._ksp2.getTolerances()[3] == 77
    projection.step()
    steady = _solver(_channel("steady", {"fluid_steady_": {"ksp_type": "gmres",
                                                           "snes_max_it": 12}}))
    assert steady.snes.getKSP().getType() == "gmres" and steady.snes.getTolerances()[3] == 12
    steady.solve_steady()
    coupled = _solver(_channel("coupled", {"fluid_coupled_": {"fieldsplit_u_pc_type": "jacobi"}},
                               linear_solver="krylov"))
    coupled.step()           # the fieldsplit sub-solvers are set up at the first solve
    (ksp_u, ksp_p) = coupled._ksp.getPC().getFieldSplitSubKSP()
    assert ksp_u.getPC().getType() == "jacobi" and ksp_p.getPC().getType() == "hypre"
    for name in ("fluid_momentum_ksp_type", "fluid_pressure_ksp_max_it", "fluid_steady_ksp_type",
                 "fluid_coupled_fieldsplit_u_pc_type", "fluid_coupled_pc_fieldsplit_type",
                 "fluid_steady_snes_linesearch_type"):
        assert not opts.hasName(name), name
    # a solver built after them has PETSc's (fdfem's) defaults again
    assert _solver(_channel("projection", {}))._ksp1.getType() == "bcgs"


def test_unknown_prefix_is_a_config_error_naming_the_prefixes():
    with pytest.raises(ConfigError) as err:
        _solver(_channel("projection", {"fluid_coupled_": {"ksp_type": "gmres"}}))
    msg = str(err.value)
    assert "petsc.fluid_coupled_" in msg and "fluid_momentum_" in msg and "\n" not in msg
    assert "fluid_pressure_update_" not in msg          # standard projection: three solves


@pytest.mark.parametrize("table", [{"fluid_steady_": {"ksp_type": [1, 2]}},
                                   {"fluid_steady_": {"-ksp_type": "gmres"}},
                                   {"fluid_steady_": "gmres"}])
def test_option_values_are_toml_scalars(table):
    with pytest.raises(ConfigError):
        _channel("steady", table)


@pytest.mark.serial
def test_unknown_prefix_exits_2(tmp_path):
    args = [sys.executable, "-m", "fdfem.run", str(DEMOS / "cavity-re100.toml"), "--quiet",
            "--out", str(tmp_path / "run"), "--set", "mesh.h=0.25",
            "--set", "petsc.fluid_momentum_.ksp_type='gmres'"]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "petsc.fluid_momentum_" in last and "fluid_steady_" in last
