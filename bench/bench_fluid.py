"""DFG 2D-2 (Re 100): accuracy of St and Cd_max against cost, all schemes, 1 and 2 ranks.

    .venv/bin/python bench/bench_fluid.py                  # the full table (long: ~1-2 h)
    .venv/bin/python bench/bench_fluid.py --levels 0 --ranks 1 --schemes coupled

Schemes: ``coupled`` (monolithic BDF2, LU), ``krylov`` (the same scheme with
``numerics.linear_solver = "krylov"``: GMRES + fieldsplit Schur; its GMRES iterations per
step and preconditioner set-ups are in the ``its_per_step`` / ``pc_setups`` columns),
``projection`` (its momentum + pressure + correction iterations per step) and ``rotational``
(the projection with the rotational pressure update, ``numerics.projection = "rotational"``).

Every case runs ``demos/dfg-2d-2.toml`` (kick-started, analysis over the last periods)
with the mesh level and time step overridden, in its own process (``mpirun -n R`` for
R > 1) so that timings do not mix.  Errors are against the refined values of
``fdfem/data/benchmarks.json`` (Cd_max 3.2274, St 0.30184).  Cost is the wall time of
the time loop per simulated second (set-up and JIT excluded) and per step; the CPU
time of rank 0 and the load average are recorded next to it because the machine is
shared.  Peer: OpenFOAM pimpleFoam (49.1k cells), the newest row of
``openfoam_accuracy.csv`` next to ``--out`` (``bench_openfoam.py --accuracy``, which
``make bench`` runs first): its cost and errors are plotted and the ratios printed with
its date; without that file no ratio is printed.

Writes ``bench/out/fluid_dfg2d2.csv`` and ``bench/out/fluid_dfg2d2.png``.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SCENE = ROOT / "demos" / "dfg-2d-2.toml"
OUT = HERE / "out" / "fluid_dfg2d2.csv"
# mesh levels: (h, h_cylinder); level 1 is what the scene ships with
LEVELS = [(0.04, 0.006), (0.03, 0.0045), (0.02, 0.003), (0.014, 0.002)]
FIELDS = ["scheme", "level", "h", "h_cylinder", "dt", "ranks", "dofs", "steps", "Cd_max", "St",
          "Cl_max", "Cd_max_err", "St_err", "Cl_max_err", "wall_per_sim_s", "step_s",
          "assembly_s", "solve_s", "cpu_rank0_s", "load", "its_per_step", "pc_setups"]
# --scheme names: the scene's time.scheme, linear solver and projection variant
SCHEMES = {"coupled": ("coupled", "mumps", "standard"), "krylov": ("coupled", "krylov", "standard"),
           "projection": ("projection", "mumps", "standard"),
           "rotational": ("projection", "mumps", "rotational")}


def worker(args: argparse.Namespace) -> None:
    """One case (run under mpirun by the driver); rank 0 prints a JSON line."""
    from mpi4py import MPI

    from fdfem.fluid.diagnostics import FlowMonitor
    from fdfem.fluid import make_fluid_solver
    from fdfem.meshing import build_mesh
    from fdfem.reference import benchmarks
    from fdfem.scene.schema import load_scene

    h, hc = LEVELS[args.level]
    time_scheme, linear_solver, projection = SCHEMES[args.scheme]
    scene = load_scene(SCENE, [f"time.scheme='{time_scheme}'", f"time.dt={args.dt}",
                               f"numerics.linear_solver='{linear_solver}'",
                               f"numerics.projection='{projection}'",
                               f"mesh.h={h}", f"mesh.params.h_cylinder={hc}"])
    md = build_mesh(scene.mesh)
    solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene)
    monitor = FlowMonitor(solver, scene, md.facet_tags, md.groups)
    solver.step()  # JIT and first factorisation outside the timing
    monitor.record(solver.t)
    its0 = _iterations(solver)
    comm = MPI.COMM_WORLD
    comm.barrier()
    cpu0, wall0 = time.process_time(), time.perf_counter()
    t_timed0 = solver.t
    for _ in range(scene.num_steps - 1):
        solver.step()
        monitor.record(solver.t)
    comm.barrier()
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    q = monitor.quantities()
    ref = benchmarks()["dfg_cylinder"]["2D-2"]["refined"]
    if comm.rank == 0:
        steps = scene.num_steps - 1
        row = {"scheme": args.scheme, "level": args.level, "h": h, "h_cylinder": hc, "dt": args.dt,
               "ranks": comm.size, "dofs": solver.num_dofs, "steps": steps,
               "Cd_max": q["Cd_max"], "St": q["St"], "Cl_max": q["Cl_max"],
               "Cd_max_err": q["Cd_max"] / ref["Cd_max"] - 1, "St_err": q["St"] / ref["St"] - 1,
               "Cl_max_err": q["Cl_max"] / ref["Cl_max"] - 1,
               "wall_per_sim_s": wall / (solver.t - t_timed0), "step_s": wall / steps,
               "assembly_s": solver.timings["assembly"], "solve_s": solver.timings["solve"],
               "cpu_rank0_s": cpu, "load": os.getloadavg()[0]}
        if args.scheme != "coupled":
            row["its_per_step"] = (_iterations(solver) - its0) / steps
        if args.scheme == "krylov":
            row["pc_setups"] = solver.krylov.setups
        print("RESULT " + json.dumps(row), flush=True)


def _iterations(solver) -> int:
    """Krylov iterations so far (GMRES of the coupled step, or the sum of the projection's
    sub-solves)."""
    its = solver.iterations
    return sum(its.values()) if isinstance(its, dict) else its


def run_case(scheme: str, level: int, dt: float, ranks: int) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--scheme", scheme,
           "--level", str(level), "--dt", str(dt)]
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks)] + cmd
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"case {scheme} level {level} dt {dt} ranks {ranks} failed:\n{out.stderr[-2000:]}")


def read_rows(path: Path) -> list[dict]:
    """Rows of a benchmark CSV with numbers as numbers again (int, float, else text);
    empty fields are left out.  Also used by bench_immersed.py."""
    if not path.exists():
        return []

    def number(value: str):
        if value.lstrip("-").isdigit():
            return int(value)
        try:
            return float(value)
        except ValueError:
            return value

    with open(path, newline="") as f:
        return [{k: number(v) for k, v in r.items() if v not in ("", None)}
                for r in csv.DictReader(f)]


def peer_row(out: Path) -> dict | None:
    """The newest OpenFOAM accuracy run next to ``out`` (bench_openfoam.py --accuracy) as
    {wall_per_sim_s, St_err, Cd_max_err, Cl_max, cells, date}, or None."""
    runs = read_rows(out.with_name("openfoam_accuracy.csv"))
    if not runs:
        return None
    r = runs[-1]
    return {"wall_per_sim_s": r["openfoam_wall_per_sim_s"], "St_err": r["openfoam_St_err"],
            "Cd_max_err": r["openfoam_Cd_max_err"], "Cl_max": r["openfoam_Cl_max"],
            "cells": r["openfoam_cells"], "date": r["date"]}


def plot(rows: list[dict], path: Path, peer: dict | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, key, label in ((axes[0], "St_err", "|St error|"), (axes[1], "Cd_max_err", "|Cd_max error|")):
        for scheme, marker in (("coupled", "o"), ("krylov", "^"), ("projection", "s")):
            for ranks, fill in ((1, "full"), (2, "none")):
                sel = [r for r in rows if r["scheme"] == scheme and r["ranks"] == ranks]
                if not sel:
                    continue
                ax.loglog([r["wall_per_sim_s"] for r in sel], [max(abs(r[key]), 1e-5) for r in sel],
                          marker=marker, fillstyle=fill, ls="", label=f"{scheme}, {ranks} rank(s)")
                for r in sel:
                    ax.annotate(f"L{r['level']} dt{r['dt']:g}", (r["wall_per_sim_s"], max(abs(r[key]), 1e-5)),
                                fontsize=6)
        if peer is not None:
            ax.loglog([peer["wall_per_sim_s"]], [abs(peer[key])], "k*", ms=10,
                      label=f"OpenFOAM pimpleFoam, {peer['cells']} cells ({peer['date']})")
        ax.axhline(0.01, color="grey", lw=0.8, ls="--")
        ax.set_xlabel("wall time per simulated second [s]")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("DFG 2D-2: error vs cost (refined St 0.30184, Cd_max 3.2274)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--scheme", default="coupled", choices=sorted(SCHEMES))
    p.add_argument("--level", type=int, default=1)
    p.add_argument("--dt", type=float, default=0.005)
    p.add_argument("--schemes", nargs="+", default=["coupled", "krylov", "projection"],
                   choices=sorted(SCHEMES))
    p.add_argument("--levels", nargs="+", type=int, default=[0, 1, 2])
    # 0.0033: the largest step at the peer's accuracy (docs/method.md)
    p.add_argument("--dts", nargs="+", type=float, default=[0.005, 0.0033, 0.0025])
    p.add_argument("--ranks", nargs="+", type=int, default=[1, 2])
    p.add_argument("--parallel-dts", nargs="+", type=float, default=[0.0033, 0.0025],
                   help="time steps of the runs on more than one rank")
    p.add_argument("--out", type=Path, default=OUT, help="CSV file (the PNG goes next to it)")
    p.add_argument("--resume", action="store_true",
                   help="keep the rows already in the CSV and run only the missing cases")
    args = p.parse_args()
    if args.worker:
        worker(args)
        return
    args.out.parent.mkdir(parents=True, exist_ok=True)
    rows = read_rows(args.out) if args.resume else []
    done = {(r["scheme"], r["level"], r["dt"], r["ranks"]) for r in rows}
    for ranks in args.ranks:
        for scheme in args.schemes:
            for level in args.levels:
                for dt in (args.dts if ranks == 1 else args.parallel_dts):
                    if (scheme, level, dt, ranks) in done:
                        continue
                    t0 = time.perf_counter()
                    row = run_case(scheme, level, dt, ranks)
                    rows.append(row)
                    print(f"{scheme:10s} L{level} dt={dt:<6g} ranks={ranks} dofs={row['dofs']:6d} "
                          f"St {100 * row['St_err']:+.2f} % Cd_max {100 * row['Cd_max_err']:+.2f} % "
                          f"Cl_max {100 * row['Cl_max_err']:+.2f} % {row['wall_per_sim_s']:.1f} s/sim-s "
                          f"({row['step_s']:.3f} s/step, load {row['load']:.1f}, case {time.perf_counter() - t0:.0f} s)",
                          flush=True)
                    with open(args.out, "w", newline="") as f:
                        w = csv.DictWriter(f, fieldnames=FIELDS)
                        w.writeheader()
                        w.writerows(rows)
    peer = peer_row(args.out)
    plot(rows, args.out.with_suffix(".png"), peer)
    if peer is None:
        print("no peer run next to the table (bench_openfoam.py --accuracy 6 --t-end 8): no ratios")
    else:
        print(f"peer ({peer['date']}): OpenFOAM {peer['cells']} cells, St {100 * peer['St_err']:+.2f} %, "
              f"Cd_max {100 * peer['Cd_max_err']:+.2f} %, Cl_max {peer['Cl_max']:.4f}, "
              f"{peer['wall_per_sim_s']:.1f} s per simulated second")
    ok = [r for r in rows if abs(r["St_err"]) < 0.01 and abs(r["Cd_max_err"]) < 0.01
          and 0.98 <= r["Cl_max"] <= 1.01]                  # the goal
    for ranks in sorted({r["ranks"] for r in ok}):
        best = min((r for r in ok if r["ranks"] == ranks), key=lambda r: r["wall_per_sim_s"])
        print(f"fastest with St, Cd_max within 1 % and Cl_max in [0.98, 1.01] on {ranks} rank(s): {best['scheme']} level {best['level']} "
              f"dt {best['dt']} ({best['dofs']} dofs): {best['wall_per_sim_s']:.1f} s per simulated second"
              + ("" if peer is None else
                 f", {peer['wall_per_sim_s'] / best['wall_per_sim_s']:.1f}x faster than the peer"))
        if peer is not None:
            # at the peer's own accuracy: the cheapest row at least as accurate in St and Cd_max
            as_good = [r for r in rows if r["ranks"] == ranks
                       and abs(r["St_err"]) <= abs(peer["St_err"])
                       and abs(r["Cd_max_err"]) <= abs(peer["Cd_max_err"])]
            if as_good:
                r = min(as_good, key=lambda r: r["wall_per_sim_s"])
                print(f"at the peer's accuracy or better on {ranks} rank(s): {r['scheme']} level "
                      f"{r['level']} dt {r['dt']}: {peer['wall_per_sim_s'] / r['wall_per_sim_s']:.1f}x "
                      "faster than the peer")
    top = max(args.levels)
    for scheme in args.schemes:
        for dt in args.parallel_dts:
            pair = {r["ranks"]: r for r in rows if r["scheme"] == scheme and r["level"] == top and r["dt"] == dt}
            if 1 in pair and 2 in pair:
                print(f"speed-up on 2 ranks, {scheme} level {top} dt {dt}: "
                      f"{pair[1]['wall_per_sim_s'] / pair[2]['wall_per_sim_s']:.2f}")
    by_case = {(r["scheme"], r["level"], r["dt"], r["ranks"]): r for r in rows}
    for (scheme, level, dt, ranks), r in sorted(by_case.items()):
        peer = by_case.get(("projection", level, dt, ranks))
        if scheme == "krylov" and peer:             # the goal: at most 2x at level 2
            print(f"krylov / projection, level {level} dt {dt} {ranks} rank(s): wall "
                  f"{r['wall_per_sim_s'] / peer['wall_per_sim_s']:.2f}, CPU "
                  f"{r['cpu_rank0_s'] / peer['cpu_rank0_s']:.2f} ({r['its_per_step']:.1f} GMRES "
                  f"iterations a step)")
        lu = by_case.get(("coupled", level, dt, ranks))
        if scheme == "krylov" and lu:               # same figures as LU to solver tolerance
            print(f"krylov - LU, level {level} dt {dt} {ranks} rank(s): " + ", ".join(
                f"{k} {r[k] - lu[k]:+.2e}" for k in ("Cd_max", "Cl_max", "St")))


if __name__ == "__main__":
    main()
