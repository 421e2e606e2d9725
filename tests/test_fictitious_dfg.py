"""Immersed DFG cylinder (fdfem.fictitious + fluid): drag against the DFG references.

The coarse 2D-1 run is in the normal suite; the convergence levels and 2D-2 (vortex
shedding, St) are slow validation runs (``make validate``)."""
from __future__ import annotations

from pathlib import Path

import pytest

from fdfem.fictitious import immersed_quantities
from fdfem.reference import benchmarks
from fdfem.scene import load_scene

DEMOS = Path(__file__).resolve().parent.parent / "demos"


def _dfg(case: str) -> dict:
    return benchmarks()["dfg_cylinder"][case]["refined"]


def test_dfg_2d_1_immersed_coarse():
    """refine_h = D/10 (10.6k dofs), order 2: Cd within 1 % (measured +0.19 %)."""
    scene = load_scene(DEMOS / "dfg-2d-1-immersed.toml", ["mesh.params.refine_h=0.01"])
    r = immersed_quantities(scene)
    cd = r["quantities"]["Cd"]
    ref = _dfg("2D-1")["Cd"]
    assert abs(cd / ref - 1) < 0.01, cd
    assert r["residual"] < 0.05 * 0.3          # |u - u_ib| inside the body vs U_max


@pytest.mark.slow
@pytest.mark.parametrize("order, tol", [(0, 0.03), (1, 0.01), (2, 0.01)])
def test_dfg_2d_1_immersed_fine(order, tol):
    """refine_h = D/40: Cd within 1 % for orders 1 and 2, 3 % for order 0."""
    scene = load_scene(DEMOS / "dfg-2d-1-immersed.toml",
                       ["mesh.params.refine_h=0.0025", f"immersed.reconstruction_order={order}"])
    cd = immersed_quantities(scene)["quantities"]["Cd"]
    assert abs(cd / _dfg("2D-1")["Cd"] - 1) < tol, cd


@pytest.mark.slow
def test_dfg_2d_2_immersed_strouhal():
    """Vortex shedding at Re = 100: St within 1 %, Cd_max within 3 %."""
    r = immersed_quantities(load_scene(DEMOS / "dfg-2d-2-immersed.toml"))
    q, ref = r["quantities"], _dfg("2D-2")
    assert abs(q["St"] / ref["St"] - 1) < 0.01, q["St"]
    assert abs(q["Cd_max"] / ref["Cd_max"] - 1) < 0.03, q["Cd_max"]
