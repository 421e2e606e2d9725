"""Text results of a run: JSON files (``summary.json``, a sweep's ``cases.json``) with
non-finite numbers as null, the versions of the stack, and the cost report.  No dolfinx,
no MPI: the sweep driver writes its files with these too."""
from __future__ import annotations

import importlib.metadata
import json
import math
import numbers
import os
import platform
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["plain", "write_json", "atomic_write_text", "versions", "cost_report"]


def plain(obj: Any) -> Any:
    """JSON-ready data: numpy arrays and numbers as Python ones, paths as text, and
    non-finite floats as None (JSON has no inf or nan)."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return plain(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _number(value: Any) -> Any:
    """JSON fallback: other number types (e.g. Fraction, Decimal) as int/float, the rest
    as text."""
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return str(value)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``NAME.tmp`` and rename it to ``path``: a reader (or a crash)
    sees the old file or the new one, never half of one."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_json(path: str | Path, data: Mapping[str, Any]) -> None:
    """``data`` as indented JSON (see :func:`plain`), written atomically."""
    atomic_write_text(path, json.dumps(plain(data), indent=2, default=_number) + "\n")


def versions() -> dict[str, str]:
    """Versions of fdfem and the stack, for the summary."""
    from fdfem import __version__
    out = {"fdfem": __version__, "python": platform.python_version(),
           "numpy": np.__version__, "machine": f"{platform.machine()} {os.cpu_count()} cores"}
    for name, dist in (("dolfinx", "fenics-dolfinx"), ("petsc4py", "petsc4py")):
        try:    # from the package metadata: a DEM-only run does not import them
            out[name] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def cost_report(timings: Mapping[str, float], wall: float, steps: int) -> str:
    """A short text table of where the time went."""
    lines = [f"wall time {wall:.2f} s over {steps} steps ({wall / max(steps, 1) * 1e3:.2f} ms/step)"]
    for k, v in sorted(timings.items(), key=lambda kv: -kv[1]):
        lines.append(f"  {k:<14s} {v:9.2f} s  {100 * v / wall if wall > 0 else 0:5.1f} %")
    return "\n".join(lines) + "\n"
