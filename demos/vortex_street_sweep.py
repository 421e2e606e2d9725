"""Von Karman vortex street against Re: immersed vs body-fitted vs Roshko / Williamson.

The paper's Fig. 2 (sec. 3.1): St and mean drag of an unconfined cylinder for
Re = 100 ... 1000, computed with the cylinder immersed (``demos/vortex-street.toml``,
HFDIB) and in the mesh (``demos/vortex-street-bodyfitted.toml``), against the Roshko
(1954) and Williamson (1988) correlations (``fdfem.reference``).  Writes
``OUT/vortex_street.csv`` (Re, method, St, Cd_mean, periods, dofs, wall) and
``OUT/vortex_street.png``.

    mpirun -n 2 .venv/bin/python demos/vortex_street_sweep.py --out results/vortex-street
    .venv/bin/python demos/vortex_street_sweep.py --re 100 --set time.t_end=40 --set analysis.start=25

Each run is a full unsteady simulation (3-4 minutes immersed, 1 minute body-fitted, on
1 rank); run it once in the background.  The figures in docs/method.md (docs/figures/vortex_street.png)
are the scenes as shipped, run by ``fdfem.sweep`` (one process per case, resumable) and
collected here:

    .venv/bin/python -m fdfem.sweep demos/vortex-street.toml \
        --set flow.reynolds=100,200,300,500,1000 --out results/vs-immersed
    .venv/bin/python -m fdfem.sweep demos/vortex-street-bodyfitted.toml \
        --set flow.reynolds=100,200,300,500,1000 --out results/vs-bodyfitted
    .venv/bin/python demos/vortex_street_sweep.py --from-sweeps results/vs-immersed \
        results/vs-bodyfitted --out results/vortex-street
"""
from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

from mpi4py import MPI

from fdfem.log import get_logger
from fdfem.reference import benchmarks, strouhal_roshko, strouhal_williamson
from fdfem.scene.schema import load_scene
from fdfem.simulation import Simulation

HERE = Path(__file__).resolve().parent
log = get_logger(__name__)


def run_one(re: float, method: str, sets: list[str]) -> dict:
    """St, Cd_mean of one run; ``method`` is 'immersed' or 'bodyfitted'."""
    name = "vortex-street.toml" if method == "immersed" else "vortex-street-bodyfitted.toml"
    scene = load_scene(HERE / name, [f"flow.reynolds={re}"] + sets)
    t0 = time.perf_counter()
    summary = Simulation(scene).run(progress=False)
    row = row_of(re, method, summary, time.perf_counter() - t0)
    log.info("Re %g %s: St %.4f Cd_mean %.4f (%d periods, %d dofs, %.0f s)", re, method,
             row["St"], row["Cd_mean"], row["periods"], row["dofs"], row["wall"])
    return row


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    re = np.linspace(50, 1000, 200)
    a1.plot(re[re < 180], [strouhal_williamson(r) for r in re[re < 180]], "k--", label="Williamson 1988")
    a1.plot(re, [strouhal_roshko(r) for r in re], "k:", label="Roshko 1954")
    unbounded = benchmarks()["cylinder_unbounded_2d"]["values"]
    for key, marker, label in (("qu_2013", "kx", "Qu et al. 2013 (2D, unbounded)"),
                               ("henderson_1995", "k+", "Henderson 1995 (2D fits)")):
        pts = [(float(r), v[key]) for r, v in unbounded.items() if key in v]
        st = [(r, p["St"]) for r, p in pts if "St" in p]
        a1.plot(*zip(*st), marker, label=label)
        a2.plot(*zip(*[(r, p["Cd_mean"]) for r, p in pts]), marker, label=label)
    for method, marker in (("immersed", "o"), ("bodyfitted", "s")):
        sel = [r for r in rows if r["method"] == method]
        a1.plot([r["Re"] for r in sel], [r["St"] for r in sel], marker, label=method)
        a2.plot([r["Re"] for r in sel], [r["Cd_mean"] for r in sel], marker, label=method)
    a1.set_xlabel("Re"), a1.set_ylabel("St"), a1.legend()
    a2.set_xlabel("Re"), a2.set_ylabel("mean Cd"), a2.legend()
    a1.set_xscale("log"), a2.set_xscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--re", type=float, nargs="+", default=[100, 200, 300, 500, 1000])
    ap.add_argument("--methods", nargs="+", default=["immersed", "bodyfitted"],
                    choices=["immersed", "bodyfitted"])
    ap.add_argument("--set", action="append", default=[], help="scene override, both scenes")
    ap.add_argument("--out", default="results/vortex-street")
    ap.add_argument("--from-sweeps", nargs=2, metavar=("IMMERSED", "BODYFITTED"),
                    help="run nothing: collect the cases of two fdfem.sweep folders")
    args = ap.parse_args()
    out = Path(args.out)
    if args.from_sweeps:
        rows = collect(*args.from_sweeps)
        write_csv(rows, out)
        plot(rows, out / "vortex_street.png")
        return
    rows = []
    for re in args.re:
        for method in args.methods:
            rows.append(run_one(re, method, args.set))
            write_csv(rows, out)                 # as we go: runs are long
    if MPI.COMM_WORLD.rank == 0:
        plot(rows, out / "vortex_street.png")


def row_of(re: float, method: str, summary: dict, wall: float) -> dict:
    """One CSV row from a run's summary; a run whose forces blew up (|Cd_mean| > 100,
    summaries written before runs stopped at a blow-up) is reported as diverged (NaN)."""
    q = summary["quantities"]
    ok = abs(q.get("Cd_mean", math.nan)) < 100
    return dict(Re=float(re), method=method, St=q.get("St", math.nan) if ok else math.nan,
                Cd_mean=q.get("Cd_mean", math.nan) if ok else math.nan,
                periods=q.get("periods", 0.0), dofs=summary["dofs"], wall=round(wall, 1),
                ranks=summary.get("ranks", 1))


def collect(immersed: str, bodyfitted: str) -> list[dict]:
    """Rows from the summaries of two ``fdfem.sweep`` folders over flow.reynolds."""
    import json
    rows = []
    for method, folder in (("immersed", immersed), ("bodyfitted", bodyfitted)):
        for path in sorted(Path(folder).glob("case-*/summary.json")):
            s = json.loads(path.read_text())
            rows.append(row_of(s["scene_as_run"]["flow"]["reynolds"], method, s, s["wall_time"]))
    return sorted(rows, key=lambda r: (r["Re"], r["method"]))


def write_csv(rows: list[dict], out: Path) -> None:
    """OUT/vortex_street.csv with the correlations next to each row (rank 0)."""
    if MPI.COMM_WORLD.rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "vortex_street.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]) + ["St_roshko", "St_williamson"])
            w.writeheader()
            for r in rows:
                w.writerow(dict(r, St_roshko=round(strouhal_roshko(r["Re"]), 5),
                                St_williamson=round(strouhal_williamson(r["Re"]), 5)
                                if r["Re"] < 180 else ""))


if __name__ == "__main__":
    main()
