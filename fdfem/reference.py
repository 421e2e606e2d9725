"""Literature reference values shipped with fdfem (see ``fdfem/data/README.md``)."""
from __future__ import annotations

import csv
import json
from functools import cache
from pathlib import Path

import numpy as np

DATA = Path(__file__).parent / "data"


@cache
def benchmarks() -> dict:
    """The reference collection (DFG, Strouhal correlations, DEM relations, ...)."""
    return json.loads((DATA / "benchmarks.json").read_text())


def ghia_re100() -> dict[str, np.ndarray]:
    """Ghia et al. (1982), Re = 100: {'u': (y, u) along x = 0.5, 'v': (x, v) along y = 0.5}."""
    rows: dict[str, list[tuple[float, float]]] = {"u": [], "v": []}
    with open(DATA / "ghia_re100.csv") as f:
        lines = [ln for ln in f if not ln.startswith("#")]
    for r in csv.DictReader(lines):
        rows[r["profile"]].append((float(r["coord"]), float(r["value"])))
    return {k: np.array(v) for k, v in rows.items()}


def strouhal_roshko(re: float) -> float:
    """Roshko (1954), eqs 2a/2b: St(Re) for 50 < Re < 150 and 300 < Re < 2000 (about 1 %)."""
    return 0.212 * (1 - 21.2 / re) if re < 200 else 0.212 * (1 - 12.7 / re)


def strouhal_williamson(re: float) -> float:
    """Williamson (1988), parallel shedding, 49 < Re < 178."""
    return -3.3265 / re + 0.1816 + 1.6e-4 * re
