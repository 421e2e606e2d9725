"""`make bench`: every benchmark in turn, each writing its CSV/JSON (and PNG/markdown) to bench/out/.

    .venv/bin/python bench/run_all.py            # all (long: the fluid table ~2 h, immersed ~1.5 h)
    .venv/bin/python bench/run_all.py --quick    # reduced versions (minutes)

Benchmarks record ratios and per-step times next to the load average they saw (the
machine may be shared); speed is measured here, never in the test suite.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

FULL = {
    # one core and the split on two, side by side with LIGGGHTS (~4 min)
    "dem": ["bench_dem.py", "--counts", "1000", "8000", "64000", "--ranks", "1", "2",
            "--repeat", "2"],
    "colour": ["bench_colour.py"],
    "immersed": ["bench_immersed.py"],
    "coupled": ["bench_coupled.py"],
    # the peer's accuracy first: bench_fluid.py's ratios and plot read it (~30 min, 1 core)
    "openfoam-accuracy": ["bench_openfoam.py", "--accuracy", "6", "--t-end", "8"],
    "fluid": ["bench_fluid.py"],
    "openfoam": ["bench_openfoam.py"],
    "settling": ["bench_settling.py"],          # full mode only: a 3D sphere, ~10 min
}
QUICK = {
    "dem": ["bench_dem.py", "--counts", "1000", "--t-end", "0.01"],
    "colour": ["bench_colour.py", "--quick"],
    "immersed": ["bench_immersed.py", "--parts", "overhead"],
    "coupled": ["bench_coupled.py", "--quick"],
    "fluid": ["bench_fluid.py", "--levels", "0", "1", "--ranks", "1", "--schemes", "projection",
              "--dts", "0.005", "--out", str(HERE / "out" / "fluid_dfg2d2_quick.csv")],
    "openfoam": ["bench_openfoam.py", "--t-end", "0.02", "--repeat", "1", "--scale", "0.5",
                 "--out", str(HERE / "out" / "openfoam_quick.csv")],
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="reduced versions of each benchmark")
    p.add_argument("--only", nargs="+", choices=sorted(FULL), help="run only these")
    args = p.parse_args()
    table = QUICK if args.quick else FULL
    failed = []
    for name in args.only or list(table):
        if name not in table:
            print(f"bench: {name} has no quick version; skipped", flush=True)
            continue
        cmd = [sys.executable, str(HERE / table[name][0]), *table[name][1:]]
        t0 = time.perf_counter()
        print(f"bench: {name}: {' '.join(cmd[1:])}", flush=True)
        rc = subprocess.call(cmd)
        print(f"bench: {name} finished in {time.perf_counter() - t0:.0f} s (exit {rc})", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print("bench: failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
