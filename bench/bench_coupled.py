"""Cost split of the coupled fluid-body step: fluid / colour / u_ib / forces / DEM / other.

    .venv/bin/python bench/bench_coupled.py               # 40 timed steps per case
    .venv/bin/python bench/bench_coupled.py --quick       # 8 timed steps per case
    .venv/bin/python bench/bench_coupled.py --profile disks-cavity   # cProfile, 1 rank

Cases: ``impeller-loose`` (demos/impeller-loose.toml, one free 4-blade impeller) and
``disks-cavity`` (demos/disks-cavity.toml if the tree has it, else the same scene built
here: the 0.1 m lid-driven cavity of the impeller scenes, Re 100, h 0.002, projection,
dt 0.002, 50 free disks d = 8 mm, rho_s / rho_f = 2, on a 12.5 mm lattice, gravity,
contact with the walls), each on 1 and 2 ranks (this script starts ``mpirun`` itself).
Per step, seconds (wall clock, and CPU time of the process, which a loaded machine
inflates less) of:

* ``fluid``: the fluid solver's step (assembly with the forcing terms, solves);
* ``colour``: body states, colour function lambda and cell lists (eqs 2, 10);
* ``reconstruction``: u_ib on the forced nodes (eqs 3-5), probes and their evaluation;
* ``forces``: eq. (7) on every body;
* ``dem``: the rest of the coupling after the fluid step (forced region, virtual-mass
  lag, DEM sub-steps with contacts);
* ``record``: the per-step body rows (bodies.csv) and the wall gaps of free bodies;
* ``other``: the rest of the step (divergence check, bookkeeping).

``non_fluid`` = everything but ``fluid``, as a fraction of the step (issue 8 goal: at
most 15 % with 50 moving bodies).  On several ranks a barrier ends the fluid step and the
before-step inside their timers, so that the time a rank waits for the other's fluid
solve counts as fluid and its wait for the other's colour and u_ib as coupling
(``--no-sync``: no barriers; the wait then lands in the next collective, mostly the
forces' reduction).  The first ``--warmup`` steps are not timed (first assemblies).  Times are the mean over ranks (CPU time on 2 ranks includes MPI's busy
waiting); the load average of the machine (which may be shared) is recorded with each
row.  Writes ``OUT/coupled.json`` and
``OUT/coupled.md`` (OUT = bench/out); runs without output folders (no fields written).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEMOS = ROOT / "demos"
PARTS = ("fluid", "colour", "reconstruction", "forces", "dem", "record", "other")
# (``other`` is the step minus the parts: the divergence check, bookkeeping)


def disks_cavity(count: int = 50, radius: float = 0.004, spacing: float = 0.0125) -> dict:
    """The 50-disk cavity of issue 8 as plain scene data (until demos/disks-cavity.toml):
    the impeller scenes' cavity (side 0.1 m, lid 1 m/s, nu 1e-3, h 0.002 = d / 4,
    projection, dt 0.002), ``count`` free disks of radius ``radius`` and density 2000 on
    a lattice of spacing ``spacing`` (first row spacing/2 off the floor), gravity -9.81,
    contact with the walls (the impeller-loose law)."""
    return dict(
        name="bench-disks-cavity", gravity=[0.0, -9.81],
        mesh=dict(builder="cavity", h=0.002, params=dict(side=0.1)),
        fluid=dict(density=1000.0, viscosity=1e-3), flow=dict(velocity=1.0, length=0.1),
        boundaries=dict(lid=dict(type="moving_wall", velocity=[1, 0]), walls=dict(type="wall")),
        time=dict(scheme="projection", dt=0.002, t_end=1.0),
        bodies=dict(count=count, shape="disk", radius=radius, density=2000.0,
                    lattice_spacing=spacing, motion="free"),
        dem=dict(box=[[0.0, 0.0], [0.1, 0.1]]),
        immersed=dict(reconstruction_order=2),
        contact=dict(stiffness=1e7, restitution=0.5, friction=0.3),
        output=dict(series_every=1, fields=False, plots=False))


def load_case(case: str, steps: int):
    """The Scene of a case cut to ``steps`` time steps, and where it came from."""
    from fdfem.scene.schema import load_scene, scene_from_dict
    path = DEMOS / f"{case}.toml"
    if case == "disks-cavity" and not path.is_file():
        scene = scene_from_dict(disks_cavity())
        source = "bench_coupled.disks_cavity()"
    else:
        scene = load_scene(path)
        source = str(path.relative_to(ROOT))
    scene.time.t_end = steps * scene.time.dt
    return scene, source


CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def _timed(record: dict, key: str, fn, barrier=None):
    """fn, adding its wall and CPU seconds to record[clock][key] on every call; with
    ``barrier`` (a communicator) the ranks wait for each other before the clock stops,
    so that the wait for the slowest rank is charged to the part that caused it."""
    def wrapper(*args, **kwargs):
        t0 = {c: clock() for c, clock in CLOCKS.items()}
        try:
            return fn(*args, **kwargs)
        finally:
            if barrier is not None:
                barrier.Barrier()
            for c, clock in CLOCKS.items():
                record[c][key] += clock() - t0[c]
    return wrapper


def measure(case: str, steps: int, warmup: int, sync: bool = True) -> dict:
    """Run ``case`` for warmup + steps steps on this communicator; the per-step split
    (mean over ranks) of the timed steps, in wall and in CPU seconds (collective).

    Instance wrappers time the driver's calls: the solver's step, the bodies' steps
    before and after it, the forcing's update (u_ib) and forces (eq. 7), the record;
    colour = before-step - u_ib (states, lambda, cell lists), DEM = after-step - forces.
    ``sync``: a barrier at the end of the fluid step and of the before-step (inside their
    timers), so that a rank's wait for the other's fluid solve is fluid time and its wait
    for the other's colour and u_ib is coupling time (without it, the wait lands in the
    first collective after it: the forces' reduction, or the fluid's first solve)."""
    import numpy as np
    from mpi4py import MPI
    from fdfem.simulation import Simulation

    comm = MPI.COMM_WORLD
    scene, source = load_case(case, steps + warmup)
    t0 = time.perf_counter()
    sim = Simulation(scene)
    setup = time.perf_counter() - t0
    calls = ("fluid", "before", "reconstruction", "forces", "after", "record")
    acc = {c: dict.fromkeys(calls, 0.0) for c in CLOCKS}
    b, f = sim.bodies, sim.bodies.forcing
    sync_comm = comm if sync and comm.size > 1 else None
    sim.solver.step = _timed(acc, "fluid", sim.solver.step, sync_comm)
    b.before_fluid_step = _timed(acc, "before", b.before_fluid_step, sync_comm)
    b.after_fluid_step = _timed(acc, "after", b.after_fluid_step)
    f.update = _timed(acc, "reconstruction", f.update)
    f.hydrodynamic_force_arrays = _timed(acc, "forces", f.hydrodynamic_force_arrays)
    sim._record = _timed(acc, "record", sim._record)
    marks: list[dict] = []

    def snapshot() -> dict:
        out = {}
        for c, clock in CLOCKS.items():
            t = acc[c]
            out[c] = dict(step=clock(), fluid=t["fluid"], colour=t["before"] - t["reconstruction"],
                          reconstruction=t["reconstruction"], forces=t["forces"],
                          dem=t["after"] - t["forces"], record=t["record"])
        return out

    def on_step(run) -> None:
        if run.steps_done in (warmup, warmup + steps):
            comm.Barrier()
            marks.append(snapshot())

    if warmup == 0:
        comm.Barrier()
        marks.append(snapshot())
    sim.run(progress=False, on_step=on_step)
    keys = ["step", *PARTS]
    local = []
    for c in CLOCKS:
        d = {k: (marks[1][c][k] - marks[0][c][k]) / steps for k in marks[1][c]}
        d["other"] = d["step"] - sum(d[k] for k in PARTS if k != "other")
        local += [d[k] for k in keys]
    mean = np.array(local) / comm.size
    comm.Allreduce(MPI.IN_PLACE, mean, op=MPI.SUM)
    row = dict(case=case, source=source, ranks=comm.size, sync=sync_comm is not None,
               bodies=len(sim.bodies.names),
               cells=comm.allreduce(sim.mesh_data.mesh.topology.index_map(2).size_local),
               dofs=sim.solver.num_dofs, steps=steps, warmup=warmup, setup_s=setup)
    for i, c in enumerate(CLOCKS):
        per = dict(zip(keys, mean[i * len(keys):(i + 1) * len(keys)].tolist()))
        pre = "" if c == "wall" else "cpu_"
        row.update({f"{pre}step_ms": 1e3 * per["step"], **{f"{pre}{k}_ms": 1e3 * per[k] for k in PARTS},
                    f"{pre}non_fluid_ms": 1e3 * (per["step"] - per["fluid"]),
                    f"{pre}non_fluid_fraction": (per["step"] - per["fluid"]) / per["step"]})
    return row


def profile(case: str, steps: int, warmup: int, out: Path, top: int = 40) -> None:
    """cProfile (CPU time) of the timed steps of ``case``, sorted by own time; under
    mpirun one file per rank (``..._rRANKofSIZE.txt``)."""
    import cProfile
    import io
    import pstats
    from mpi4py import MPI
    from fdfem.simulation import Simulation
    comm = MPI.COMM_WORLD
    scene, _ = load_case(case, steps + warmup)
    sim = Simulation(scene)
    prof = cProfile.Profile(time.process_time)     # CPU time: less distorted by a loaded machine

    def on_step(run) -> None:
        if run.steps_done == warmup:
            prof.enable()

    sim.run(progress=False, on_step=on_step)
    prof.disable()
    buf = io.StringIO()
    stats = pstats.Stats(prof, stream=buf)
    stats.sort_stats("tottime").print_stats(top)
    stats.sort_stats("cumulative").print_stats(top)
    out.mkdir(parents=True, exist_ok=True)
    rank = f"_r{comm.rank}of{comm.size}" if comm.size > 1 else ""
    path = out / f"coupled_profile_{case}{rank}.txt"
    path.write_text(buf.getvalue())
    if comm.rank == 0:
        print(buf.getvalue()[:6000])
        print(f"profile written to {path}")


def machine() -> dict:
    """What the numbers were measured on (the machine may be shared)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return dict(host=platform.node(), cpu=cpu, cores=os.cpu_count(), python=platform.python_version())


def run_case(case: str, ranks: int, steps: int, warmup: int, tmp: Path,
             sync: bool = True) -> dict:
    """One case on ``ranks`` ranks in a child process (under mpirun for more than one)."""
    out = tmp / f"{case}-{ranks}.json"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", case,
           "--steps", str(steps), "--warmup", str(warmup), "--result", str(out)]
    if not sync:
        cmd.append("--no-sync")
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    load = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not out.is_file():
        tail = (proc.stderr.strip().splitlines() or ["?"])[-1]
        return dict(case=case, ranks=ranks, error=tail, load=load[0])
    row = json.loads(out.read_text())
    row.update(load=load[0], load_after=os.getloadavg()[0], run_wall_s=wall)
    return row


def table(rows: list[dict], info: dict, clock: str = "wall") -> str:
    """The rows as a markdown table (ms per step, % of the step) of one clock."""
    pre = "" if clock == "wall" else "cpu_"
    head = ("| case | bodies | ranks | step ms | fluid | colour | u_ib | forces | DEM | record"
            " | other | non-fluid | load |")
    lines = [f"Coupled step split ({clock} time per rank), {info['date']}, {info['machine']['cpu']} "
             f"({info['machine']['cores']} cores), {info['steps']} timed steps after "
             f"{info['warmup']}; ms per step (% of the step); load = 1-min load average; "
             f"{'a barrier ends the fluid step and the before-step' if info.get('sync') else 'no barriers'}",
             "", head,
             "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['case']} | | {r['ranks']} | failed: {r['error']} |")
            continue
        s = r[pre + "step_ms"]
        cells = [f"{r[pre + k + '_ms']:.1f} ({100 * r[pre + k + '_ms'] / s:.1f} %)" for k in PARTS]
        lines.append(f"| {r['case']} | {r['bodies']} | {r['ranks']} | {s:.1f} | " + " | ".join(cells)
                     + f" | {r[pre + 'non_fluid_ms']:.1f} ({100 * r[pre + 'non_fluid_fraction']:.1f} %)"
                     + f" | {r['load']:.2f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="8 timed steps per case (else 40)")
    ap.add_argument("--cases", nargs="+", default=["impeller-loose", "disks-cavity"])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, help="timed steps (default 8 quick, 40 full)")
    ap.add_argument("--warmup", type=int, default=3, help="untimed first steps")
    ap.add_argument("--out", default=str(HERE / "out"))
    ap.add_argument("--tag", default="", help="suffix of the output files (coupled_TAG.*)")
    ap.add_argument("--no-sync", action="store_true",
                    help="no barrier after the fluid step and the before-step (a rank's wait "
                         "for another then lands in the next collective's part)")
    ap.add_argument("--profile", metavar="CASE", help="cProfile CASE instead (under mpirun: a file per rank)")
    ap.add_argument("--worker", metavar="CASE", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args()
    steps = args.steps or (8 if args.quick else 40)
    out = Path(args.out)
    if args.worker:
        row = measure(args.worker, steps, args.warmup, sync=not args.no_sync)
        from mpi4py import MPI
        if MPI.COMM_WORLD.rank == 0:
            Path(args.result).write_text(json.dumps(row))
        return 0
    if args.profile:
        profile(args.profile, steps, args.warmup, out)
        return 0
    import tempfile
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            for ranks in args.ranks:
                row = run_case(case, ranks, steps, args.warmup, Path(tmp), sync=not args.no_sync)
                print(json.dumps(row), flush=True)
                rows.append(row)
    info = dict(date=time.strftime("%Y-%m-%d %H:%M"), machine=machine(), steps=steps,
                sync=not args.no_sync,
                warmup=args.warmup, quick=args.quick)
    out.mkdir(parents=True, exist_ok=True)
    stem = "coupled" + (f"_{args.tag}" if args.tag else "")
    (out / f"{stem}.json").write_text(json.dumps(dict(info, rows=rows), indent=1))
    md = table(rows, info) + "\n" + table(rows, info, "cpu")
    (out / f"{stem}.md").write_text(md)
    print(md)
    return 1 if any("error" in r for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
