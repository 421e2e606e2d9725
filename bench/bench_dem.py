"""DEM speed of demos/dem-box.toml, fdfem side by side with LIGGGHTS (same scene, same step).

    .venv/bin/python bench/bench_dem.py                        # N = 1000, 8000; 1 rank
    .venv/bin/python bench/bench_dem.py --counts 8000 --ranks 1 2 --repeat 2
    .venv/bin/python bench/bench_dem.py --counts 1000 --t-end 0.01   # quick

Each run is its own process (``mpirun -n R`` for R > 1), so its CPU time and peak
memory are that run's alone (``os.wait4``).  fdfem runs the scene at dt_dem = t_c /
``--substeps`` (default 50); LIGGGHTS (Debian ``liggghts``, if on the PATH) runs the
same set-up from an input script written here from the scene into a temporary folder:
the same initial lattice and velocities (fdfem's own, read as a data file), box walls,
the linear spring-dashpot with constant c_n (``hooke/stiffness absolute_damping on``),
the tangential history spring k_t with the Coulomb limit, gravity, the same step and
Verlet skin.  N = 64000 fills a box 2 x 2 x 2 times larger (the 20 x 20 x 40 mm box holds
only 8000 on the lattice); ``--t-end-large`` sets its shorter simulated time.

fdfem and the peer alternate (order swapped every repetition); each row is one pair of
runs: DEM loop wall time of each (fdfem: time in ``DemSystem.advance``; LIGGGHTS: its
"Loop time"), CPU time of each whole process (user + sys, all ranks), peak memory,
kinetic energy (translation + rotation) and mean height at the end, the load average before and after, and the
ratio ``speed_ratio`` = LIGGGHTS loop time / fdfem loop time (> 1: fdfem is faster).
Writes ``bench/out/dem.csv``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "demos" / "dem-box.toml"
LARGE = 8000          # above this N the box is doubled in every direction
# both codes' MPI runs: a rank waiting for a message yields its core (on a shared
# machine a busy-polling rank takes the time slice its partner needs)
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1", "OMPI_MCA_mpi_yield_when_idle": "1"}


def scene_sets(count: int, t_end: float, substeps: int) -> list[str]:
    """The ``--set`` overrides of dem-box.toml for ``count`` spheres."""
    sets = [f"bodies.count={count}", f"time.t_end={t_end}",
            f"contact.substeps_per_contact={substeps}"]
    if count > LARGE:
        sets.append("dem.box=[[0.0,0.0,0.0],[0.04,0.04,0.08]]")
    return sets


# --- fdfem ------------------------------------------------------------------------------
def run_one(count: int, t_end: float, substeps: int) -> dict[str, Any] | None:
    """Run the scene with ``count`` spheres in this process (every rank of the
    communicator); returns the quantities on rank 0, CPU time summed over the ranks."""
    import resource

    from mpi4py import MPI

    from fdfem.scene.schema import load_scene
    from fdfem.simulation import run_scene

    comm = MPI.COMM_WORLD
    with tempfile.TemporaryDirectory() as tmp:
        # numba's kernels loaded (or compiled) before the timed run, the split ones too
        warm = load_scene(SCENE, ["bodies.count=8", "time.t_end=2e-4", "dem.split_min_bodies=0"])
        run_scene(warm, Path(tmp) / "warm", overwrite=True, progress=False)
        load0 = os.getloadavg()[0]
        ru0 = resource.getrusage(resource.RUSAGE_SELF)
        q = run_scene(load_scene(SCENE, scene_sets(count, t_end, substeps)), Path(tmp) / "run",
                      overwrite=True, progress=False)["quantities"]
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
    cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    q["cpu_s"] = comm.allreduce(cpu)
    q["peak_memory_mb"] = comm.allreduce(q["peak_memory_mb"], op=MPI.MAX)
    q["load_before"] = load0
    q["load_after"] = os.getloadavg()[0]
    return q if comm.rank == 0 else None


def launch(cmd: Sequence[str], ranks: int, cwd: str | None = None) -> tuple[str, Any, float]:
    """Run ``cmd`` (under ``mpirun -n ranks`` if ranks > 1); returns (stdout, rusage of the
    process tree, wall seconds)."""
    if ranks > 1:
        cmd = ["mpirun", "-n", str(ranks), *cmd]
    env = {**os.environ, **MPI_ENV}
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, text=True, cwd=cwd,
                                env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        out.seek(0)
        text = out.read()
    if proc.returncode:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{text[-3000:]}")
    return text, usage, wall


def run_fdfem(count: int, t_end: float, substeps: int, ranks: int) -> dict[str, Any]:
    text, usage, wall = launch([sys.executable, __file__, "--one", str(count), "--t-end",
                                str(t_end), "--substeps", str(substeps)], ranks)
    # the result line, without the terminal codes another rank's log may put around it
    plain = re.sub(r"\x1b\[[0-9;]*m", "", text)
    rows = [ln.strip() for ln in plain.splitlines() if ln.strip().startswith("{")]
    if not rows:     # exit 0 but no result (e.g. mpirun lost a rank)
        raise RuntimeError(f"fdfem N={count} on {ranks} rank(s) wrote no result:\n{text[-3000:]}")
    q = json.loads(rows[-1])
    return {"loop_s": q["wall_time_s"], "cpu_s": q["cpu_s"],
            "process_cpu_s": usage.ru_utime + usage.ru_stime, "process_wall_s": wall,
            "memory_mb": q["peak_memory_mb"], "kinetic_energy": q["kinetic_energy"],
            "mean_z": q["mean_z"], "dem_dt": q["dem_dt"], "dem_steps": q["dem_steps"],
            "contacts": q["contacts"], "rebuilds": q["neighbour_rebuilds"],
            "load_before": q["load_before"], "load_after": q["load_after"]}


# --- LIGGGHTS ---------------------------------------------------------------------------
def liggghts_executable() -> str | None:
    return shutil.which("liggghts") or shutil.which("lmp")


def liggghts_case(count: int, t_end: float, substeps: int) -> dict[str, Any]:
    """The LIGGGHTS input of the scene (script text and data file text) from fdfem's own
    set-up: bodies, walls, contact law and DEM step of the DemSystem."""
    from fdfem.scene.schema import load_scene
    from fdfem.simulation.dem_only import dem_system_of_scene

    scene = load_scene(SCENE, scene_sets(count, t_end, substeps))
    system = dem_system_of_scene(scene)
    c = scene.contact
    if c.model != "linear" or c.damping is None:
        raise ValueError("the LIGGGHTS peer needs contact.model = 'linear' with a constant "
                         "contact.damping (hooke/stiffness absolute_damping)")
    b = system.bodies
    lower, upper = scene.dem.box
    atoms = "\n".join(f"{k + 1} 1 {2 * b.radius[k]:.17g} {b.mass[k] / (4.18879020478639 * b.radius[k] ** 3):.17g} "
                      f"{b.position[k, 0]:.17g} {b.position[k, 1]:.17g} {b.position[k, 2]:.17g}"
                      for k in range(b.n))
    vels = "\n".join(f"{k + 1} {b.velocity[k, 0]:.17g} {b.velocity[k, 1]:.17g} "
                     f"{b.velocity[k, 2]:.17g} {b.omega[k, 0]:.17g} {b.omega[k, 1]:.17g} "
                     f"{b.omega[k, 2]:.17g}" for k in range(b.n))
    data = (f"fdfem {scene.name}\n\n{b.n} atoms\n1 atom types\n\n"
            + "".join(f"{lower[a]!r} {upper[a]!r} {x}lo {x}hi\n" for a, x in enumerate("xyz"))
            + f"\nAtoms\n\n{atoms}\n\nVelocities\n\n{vels}\n")
    model = "model hooke/stiffness tangential history"
    options = "absolute_damping on tangential_damping " + ("on" if c.tangential_damping > 0 else "off")
    walls = "\n".join(f"fix wall{2 * a + s} all wall/gran {model} primitive type 1 {x}plane "
                      f"{(lower, upper)[s][a]!r} {options}"
                      for a, x in enumerate("xyz") for s in (0, 1))
    g = list(scene.gravity) + [0.0] * 3
    gn = sum(v * v for v in g[:3]) ** 0.5
    per_outer = math.ceil(scene.time.dt / system.dt - 1e-9)   # as DemSystem.advance
    dt = scene.time.dt / per_outer
    steps = round(t_end / dt)
    script = f"""# LIGGGHTS input written by bench/bench_dem.py from {SCENE.name} (N = {b.n})
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
read_data data.txt
neighbor {system.skin!r} bin
neigh_modify delay 0
fix m1 all property/global kn peratomtypepair 1 {c.stiffness!r}
fix m2 all property/global kt peratomtypepair 1 {c.stiffness * c.tangential_stiffness_ratio!r}
fix m3 all property/global gamman_abs peratomtypepair 1 {c.damping!r}
fix m4 all property/global gammat_abs peratomtypepair 1 {c.tangential_damping!r}
fix m5 all property/global coefficientFriction peratomtypepair 1 {c.friction!r}
pair_style gran {model} {options}
pair_coeff * *
timestep {dt!r}
{walls}
fix grav all gravity {gn!r} vector {g[0] / gn!r} {g[1] / gn!r} {g[2] / gn!r}
fix integr all nve/sphere
compute zmean all reduce ave z
compute erot all erotate/sphere
compute etrans all ke
variable energy equal c_etrans+c_erot
thermo_style custom step atoms v_energy c_zmean
thermo {max(steps // 10, 1)}
thermo_modify norm no lost ignore
run {steps}
"""
    return {"script": script, "data": data, "dem_dt": dt, "dem_steps": steps}


def write_liggghts_case(folder: str, count: int, t_end: float, substeps: int) -> None:
    """in.dem and data.txt into ``folder``; their step count on stdout (JSON)."""
    case = liggghts_case(count, t_end, substeps)
    (Path(folder) / "in.dem").write_text(case["script"])
    (Path(folder) / "data.txt").write_text(case["data"])
    print(json.dumps({"dem_dt": case["dem_dt"], "dem_steps": case["dem_steps"]}), flush=True)


def run_liggghts(exe: str, count: int, t_end: float, substeps: int, ranks: int) -> dict[str, Any]:
    """LIGGGHTS on the case (written by a child process, so that this process stays
    small: a forked child's peak memory counts its parent's pages before the exec)."""
    with tempfile.TemporaryDirectory() as tmp:
        text, _, _ = launch([sys.executable, __file__, "--liggghts-case", tmp, "--one", str(count),
                             "--t-end", str(t_end), "--substeps", str(substeps)], 1)
        case = json.loads(text.strip().splitlines()[-1])
        load0 = os.getloadavg()[0]
        text, usage, wall = launch([exe, "-in", "in.dem", "-log", "none"], ranks, cwd=tmp)
    loop = re.search(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps", text)
    own = re.search(r"Memory usage per processor = ([0-9.eE+-]+) Mbytes", text)
    last = [ln.split() for ln in text.splitlines() if re.match(rf"\s*{case['dem_steps']}\s+\d+\s", ln)]
    return {"loop_s": float(loop.group(1)), "cpu_s": usage.ru_utime + usage.ru_stime,
            "process_cpu_s": usage.ru_utime + usage.ru_stime, "process_wall_s": wall,
            "memory_mb": usage.ru_maxrss / 1024.0, "own_memory_mb": float(own.group(1)),
            "kinetic_energy": float(last[-1][2]) if last else float("nan"),
            "mean_z": float(last[-1][3]) if last else float("nan"),
            "dem_dt": case["dem_dt"], "dem_steps": case["dem_steps"],
            "load_before": load0, "load_after": os.getloadavg()[0]}


# --- profile ----------------------------------------------------------------------------
def profile(count: int, t_settle: float, substeps: int, calls: int = 100) -> None:
    """Where a DEM step's time goes at ``count`` spheres after ``t_settle`` s of settling:
    each kernel of the fused sub-step timed alone (best of 5 batches of ``calls``), and
    the whole sub-step, in ns per body and step."""
    import numpy as np

    from fdfem.dem import kernels
    from fdfem.dem.narrow_phase import pair_forces
    from fdfem.dem.walls import plane_wall_forces
    from fdfem.scene.schema import load_scene
    from fdfem.simulation.dem_only import dem_system_of_scene

    s = dem_system_of_scene(load_scene(SCENE, scene_sets(count, 1.0, substeps)))
    while s.time < t_settle - 1e-12:
        s.advance(1e-3)
    b, h = s.bodies, s.dt
    bodies, loads, lists, walls = s._body_arrays(), s._loads(), s._lists(), s._walls()
    sphere, others = kernels.sphere_bodies(b.motion, b.principal, b.dim)
    lim = (0.5 * s.skin) ** 2

    def best(f) -> float:
        f()
        out = []
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(calls):
                f()
            out.append((time.perf_counter() - t0) / calls)
        return min(out) / count * 1e9

    counts = np.zeros(3, np.int64)
    parts = {
        "body pass (kicks, drift, turn, rebuild test)": best(lambda: kernels._body_pass(
            0.0, 3, lim, sphere, others, b.position, b.velocity, b.quat, b.angmom, b.omega,
            b.principal, b.motion, b.axis, b.axis_inertia, b.inv_mass, b.force, b.torque,
            s.cforce, s.ctorque, s.fext, s.text, s.ref_pos, s.select, s.turn, 0, count)),
        "pair forces": best(lambda: pair_forces(
            s.pair_i, s.pair_j, s.hist, s.npairs[0], b.position, b.velocity, b.omega, b.radius,
            b.inv_mass, b.round, s.cforce, s.ctorque, s.par, h)),
        "wall forces": best(lambda: plane_wall_forces(
            s.wall_p, s.wall_n, s.wall_v, s.near, s.npairs[1], s.whist, b.position, b.velocity, b.omega,
            b.radius, b.mass, b.inv_mass, b.round, s.cforce, s.ctorque, s.par, h)),
    }
    rebuild = best(lambda: kernels.rebuild_lists(b.position, b.radius, s.skin, lists, walls))
    steps = 500
    kernels.substeps(1, h, 3, True, s.skin, bodies, loads, lists, walls, s.par, counts)
    counts[:] = 0
    t0 = time.perf_counter()
    kernels.substeps(steps, h, 3, True, s.skin, bodies, loads, lists, walls, s.par, counts)
    total = (time.perf_counter() - t0) / steps / count * 1e9
    parts["rebuilds (amortised)"] = rebuild * counts[2] / steps
    print(f"N = {count}, t = {s.time:.3g} s: {s.npairs[0]} pairs, {s.num_contacts} touching, "
          f"{s.npairs[1]} wall entries; {counts[2]} rebuilds in {steps} steps; "
          f"load {os.getloadavg()[0]:.2f}")
    print(f"{'part':48s} ns/body-step   share")
    for name, v in parts.items():
        print(f"{name:48s} {v:10.1f}   {100 * v / total:5.1f} %")
    print(f"{'fused sub-step (substeps kernel)':48s} {total:10.1f}   100.0 %")


# --- table ------------------------------------------------------------------------------
def table_row(n: int, ranks: int, t_end: float, rep: int, f: dict, p: dict | None) -> dict:
    row = {"N": n, "ranks": ranks, "repeat": rep, "t_end_s": t_end,
           "dem_dt_s": f"{t_end / f['dem_steps']:.6g}",
           "dem_steps": f["dem_steps"],
           "fdfem_wall_s": round(f["loop_s"], 3), "fdfem_cpu_s": round(f["cpu_s"], 3),
           "fdfem_memory_mb": round(f["memory_mb"], 1),
           "fdfem_ns_per_particle_step": round(1e9 * f["loop_s"] / (n * f["dem_steps"]), 2),
           "fdfem_kinetic_energy": f"{f['kinetic_energy']:.6g}", "fdfem_mean_z": f"{f['mean_z']:.6g}",
           "contacts_at_end": f["contacts"], "neighbour_rebuilds": f["rebuilds"],
           "fdfem_load": f"{f['load_before']:.2f}/{f['load_after']:.2f}"}
    keys = ("liggghts_wall_s", "liggghts_cpu_s", "liggghts_memory_mb", "liggghts_own_memory_mb",
            "liggghts_kinetic_energy",
            "liggghts_mean_z", "liggghts_load", "speed_ratio", "cpu_ratio")
    if p is None:
        return {**row, **{k: "" for k in keys}}
    return {**row, "liggghts_wall_s": round(p["loop_s"], 3), "liggghts_cpu_s": round(p["cpu_s"], 3),
            "liggghts_memory_mb": round(p["memory_mb"], 1),
            "liggghts_own_memory_mb": round(p["own_memory_mb"], 1),
            "liggghts_kinetic_energy": f"{p['kinetic_energy']:.6g}",
            "liggghts_mean_z": f"{p['mean_z']:.6g}",
            "liggghts_load": f"{p['load_before']:.2f}/{p['load_after']:.2f}",
            "speed_ratio": round(p["loop_s"] / f["loop_s"], 3),
            "cpu_ratio": round(p["cpu_s"] / f["cpu_s"], 3)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--counts", type=int, nargs="+", default=[1000, 8000])
    p.add_argument("--ranks", type=int, nargs="+", default=[1])
    p.add_argument("--t-end", type=float, default=0.05, help="simulated time [s]")
    p.add_argument("--t-end-large", type=float, default=0.01,
                   help=f"simulated time for N > {LARGE} [s]")
    p.add_argument("--substeps", type=int, default=50, help="DEM step = t_c / substeps")
    p.add_argument("--repeat", type=int, default=1, help="pairs of runs per (N, ranks)")
    p.add_argument("--no-peer", action="store_true", help="fdfem only")
    p.add_argument("--profile", type=float, default=None, metavar="T_SETTLE",
                   help="profile the kernels at each N after T_SETTLE s of settling, then exit")
    p.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    p.add_argument("--liggghts-case", default=None, help=argparse.SUPPRESS)
    p.add_argument("--out", default=str(HERE / "out" / "dem.csv"))
    a = p.parse_args(argv)
    if a.liggghts_case is not None:
        write_liggghts_case(a.liggghts_case, a.one, a.t_end, a.substeps)
        return 0
    if a.one is not None:
        q = run_one(a.one, a.t_end, a.substeps)
        if q is not None:
            print(json.dumps(q), flush=True)
        return 0
    if a.profile is not None:
        for n in a.counts:
            profile(n, a.profile, a.substeps)
        return 0
    exe = None if a.no_peer else liggghts_executable()
    if exe is None and not a.no_peer:
        print("bench_dem: LIGGGHTS not found (liggghts/lmp): peer skipped", flush=True)
    rows = []
    for rep in range(a.repeat):
        for n in a.counts:
            t_end = a.t_end if n <= LARGE else a.t_end_large
            for ranks in a.ranks:
                order = ("fdfem", "peer") if rep % 2 == 0 else ("peer", "fdfem")
                res: dict[str, Any] = {}
                for who in order:
                    if who == "fdfem":
                        res[who] = run_fdfem(n, t_end, a.substeps, ranks)
                    elif exe:
                        res[who] = run_liggghts(exe, n, t_end, a.substeps, ranks)
                row = table_row(n, ranks, t_end, rep, res["fdfem"], res.get("peer"))
                rows.append(row)
                print(", ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
