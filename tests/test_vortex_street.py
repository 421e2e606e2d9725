"""The shipped vortex street against the unbounded 2D literature (benchmarks.json
``cylinder_unbounded_2d``), and its Re = 1000 run to the end against the body-fitted
twin (``make validate``: 2-5 min a run on 1 rank).  The coarse CI guard of the Re 1000
blow-up's cause is tests/test_backflow.py."""
from pathlib import Path

import numpy as np
import pytest

from fdfem.reference import benchmarks
from fdfem.scene.schema import load_scene
from fdfem.simulation import Simulation

SCENE = Path(__file__).resolve().parents[1] / "demos" / "vortex-street.toml"
TWIN = SCENE.with_name("vortex-street-bodyfitted.toml")


def _run(re: float, scene_file: Path = SCENE) -> tuple[dict, Simulation]:
    scene = load_scene(scene_file, [f"flow.reynolds={re}", "output.fields=false",
                                    "output.plots=false"])
    sim = Simulation(scene)
    return sim.run(progress=False)["quantities"], sim


@pytest.mark.slow
@pytest.mark.parametrize("re", [100, 150])
def test_unconfined_cylinder_matches_unbounded_values(re):
    """St and Cd_mean within 2 % of Qu et al. (2013) (measured at Re 100: -0.3 % and
    +0.5 %, at Re 150 -0.4 % and +0.05 %; the old 24 D wide scene: +4.0 % and +5.2 %)."""
    ref = benchmarks()["cylinder_unbounded_2d"]["reference"][str(re)]
    q, _ = _run(re)
    assert q["periods"] >= 4
    assert q["St"] == pytest.approx(ref["St"], rel=0.02)
    assert q["Cd_mean"] == pytest.approx(ref["Cd_mean"], rel=0.02)


@pytest.mark.slow
def test_re1000_runs_to_the_end_within_4_percent_of_the_twin():
    """The immersed street at Re = 1000 (blew up at t = 67.5 before the backflow term):
    completed, velocities bounded by a few U, and St within 4 % of the body-fitted twin
    run here (measured: 0.2431 against 0.2347, +3.6 %; at the former dt 0.04: +5.2 %)."""
    q, sim = _run(1000)
    assert sim.status == "completed"
    assert np.all(np.isfinite(sim.series()["Cd"]))
    assert float(np.abs(sim.solver.u.x.array).max()) < 5.0
    twin, _ = _run(1000, TWIN)
    assert q["periods"] >= 6 and twin["periods"] >= 6
    assert q["St"] == pytest.approx(twin["St"], rel=0.04)
