"""fdfem.dem imports no dolfinx (a DEM-only scene runs without a mesh): every module of
the package, imported in a fresh interpreter, leaves dolfinx out of sys.modules."""
import subprocess
import sys

import pytest

pytestmark = pytest.mark.serial

CHECK = """
import importlib, pkgutil, sys
import fdfem.dem
names = [m.name for m in pkgutil.walk_packages(fdfem.dem.__path__, "fdfem.dem.")]
for name in names:
    importlib.import_module(name)
assert len(names) >= 10, names
bad = sorted(m for m in sys.modules if m == "dolfinx" or m.startswith("dolfinx."))
assert not bad, bad
print(len(names))
"""


def test_dem_imports_no_dolfinx():
    proc = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


RUN_DEM_SCENE = """
import sys, tempfile
from pathlib import Path
from fdfem.scene.schema import load_scene
from fdfem.simulation import run_scene
with tempfile.TemporaryDirectory() as tmp:
    summary = run_scene(load_scene(sys.argv[1], ["bodies.count=20", "time.t_end=0.002"]),
                        Path(tmp) / "run", progress=False)
assert summary["quantities"]["num_bodies"] == 20, summary["quantities"]
loaded = sorted(m for m in ("dolfinx", "petsc4py", "gmsh", "ufl", "basix") if m in sys.modules)
assert not loaded, loaded
assert summary["versions"]["dolfinx"], summary["versions"]   # from the package metadata
"""


def test_a_dem_only_scene_runs_without_the_fluid_stack():
    """A DEM-only scene (demos/dem-box.toml) imports neither dolfinx nor PETSc, gmsh or
    UFL (measured: 0.70 instead of 1.06 s and 157 instead of 242 MB for a short run of
    ``fdfem.run``), and its summary still names their versions."""
    from pathlib import Path
    scene = Path(__file__).resolve().parents[1] / "demos" / "dem-box.toml"
    proc = subprocess.run([sys.executable, "-c", RUN_DEM_SCENE, str(scene)], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
