"""The driver of a DEM-only scene: no mesh, no fluid.

The scene's bodies (:func:`fdfem.dem.population.build_bodies`) in the box of
``dem.box`` (six plane walls, four in 2D) are advanced by a
:class:`fdfem.dem.system.DemSystem` one outer step ``time.dt`` at a time (sub-cycled at
the DEM step), in the loop every run shares (progress, checkpoints, clean stop).  On
several ranks the system splits its contacts across them (every rank still holds and
advances every body: :mod:`fdfem.dem.system`).
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from mpi4py import MPI

from fdfem.dem.contact_law import ContactModel
from fdfem.dem.output import run_quantities, series_row, write_bodies, write_series
from fdfem.dem.population import build_bodies, scene_dimension
from fdfem.dem.rigid import RigidBodies
from fdfem.dem.system import DemSystem
from fdfem.dem.walls import box_walls
from fdfem.io.summary import versions
from fdfem.log import get_logger
from fdfem.scene.config import ConfigError, to_dict
from fdfem.scene.schema import Scene
from fdfem.simulation.stepping import SteppedRun

log = get_logger(__name__)

__all__ = ["DemSimulation"]


def dem_system_of_scene(scene: Scene, comm: Any = None, **split: int) -> DemSystem:
    """The bodies of a DEM-only scene, inside the walls of ``dem.box`` (checked), as a
    DemSystem with the scene's contact law, gravity and DEM step (the sub-cycle split
    across the ranks of ``comm``, if given, from ``dem.split_min_bodies`` bodies per rank;
    ``split``: ``split_min_bodies`` instead)."""
    dim = scene_dimension(scene)
    bodies = build_bodies(scene, dim)
    walls = []
    if scene.dem.box:
        lower, upper = scene.dem.box
        if len(lower) < dim or len(upper) < dim or any(u <= l for l, u in zip(lower[:dim], upper[:dim])):
            raise ConfigError(f"dem.box = {scene.dem.box!r} must be [[lower], [upper]] with lower < upper")
        walls = box_walls(lower, upper, dim)
        _check_inside(bodies, lower, upper, dim)
    model = ContactModel.from_config(scene.contact)
    split.setdefault("split_min_bodies", scene.dem.split_min_bodies)
    return DemSystem(bodies, model, walls, scene.gravity, dt=scene.dem.dt, t_end=scene.time.t_end,
                     comm=comm, **split)


def _check_inside(bodies: RigidBodies, lower, upper, dim: int) -> None:
    lo, hi = np.asarray(lower[:dim]), np.asarray(upper[:dim])
    x, r = bodies.position[:, :dim], bodies.radius[:, None]
    inside = np.all((x - r >= lo - 1e-12) & (x + r <= hi + 1e-12), axis=1)
    if not inside.all():
        raise ConfigError(f"body '{bodies.names[int(np.flatnonzero(~inside)[0])]}' is not inside dem.box")


class DemSimulation(SteppedRun):
    """A DEM-only scene (no mesh, no fluid) in the shared loop.

    Its own state (besides the system's and the bodies'): the simulated time ``t``, the
    step counter ``k``, the wall time ``wall`` spent in the DEM and the series ``rows``."""

    system: DemSystem
    bodies: RigidBodies
    t: float
    k: int
    wall: float
    rows: np.ndarray

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> None:
        t0 = time.perf_counter()
        self.scene, self.comm = scene, comm
        self.system = dem_system_of_scene(scene, comm)
        if comm.size > 1 and self.system.comm is None:
            log.warning("the DEM sub-cycle is not split across ranks (Python path of general "
                        "shapes/walls, fewer than dem.split_min_bodies bodies per rank, or no "
                        "MPI library for numba): every rank repeats the whole computation")
        self.bodies = self.system.bodies
        log.info(f"DEM: {self.bodies.n} bodies ({self.bodies.dim}D), "
                 f"t_c = {self.system.contact_duration:.4g} s, dt = {self.system.dt:.4g} s, "
                 f"{math.ceil(scene.time.t_end / self.system.dt)} steps")
        self.t, self.k, self.wall = 0.0, 0, 0.0
        self.rows = np.array([series_row(self.t, self.system)])
        self.setup = time.perf_counter() - t0
        self.steps_done = 0
        self.status = "running"

    @property
    def time(self) -> float:
        return self.t

    @property
    def done(self) -> bool:
        return self.t >= self.scene.time.t_end * (1 - 1e-12)

    def _advance(self) -> None:
        """One outer step (the last one shortened to end at t_end); a series row every
        ``output.series_every`` steps and at the end."""
        h = min(self.scene.time.dt, self.scene.time.t_end - self.t)
        t0 = time.perf_counter()
        self.system.advance(h)
        self.wall += time.perf_counter() - t0
        self.t += h
        self.k += 1
        if self.k % self.scene.output.series_every == 0 or self.done:
            self.rows = np.vstack([self.rows, series_row(self.t, self.system)])
        if not np.all(np.isfinite(self.bodies.position)):
            raise FloatingPointError(f"DEM state is not finite at t = {self.t:.4g} s")

    def _record(self) -> None:
        pass                            # _advance records the rows (at its own times)

    # -- state ----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """The run's own state: t, k, wall and the series rows (a checkpoint saves the
        system and the bodies by their own ``state()``)."""
        return {"rows": self.rows.copy(), "t": float(self.t), "k": int(self.k),
                "wall": float(self.wall)}

    def load_state(self, state: Mapping[str, Any]) -> None:
        self.rows = np.array(state["rows"], float)
        self.t, self.k, self.wall = float(state["t"]), int(state["k"]), float(state["wall"])

    def _state_objects(self) -> dict[str, Any]:
        return {"dem_system": self.system, "bodies": self.bodies, "dem_scene": self}

    # -- results ----------------------------------------------------------------------------
    def quantities(self) -> dict[str, Any]:
        return run_quantities(self.system, self.wall)

    def _summary(self, wall: float) -> dict[str, Any]:
        return {"scene": self.scene.name, "status": self.status,
                "scene_as_run": to_dict(self.scene), "versions": versions(),
                "ranks": self.comm.size, "steps": self.steps_done, "t": self.t,
                "wall_time": wall + self.setup,
                "timings": {"setup": self.setup, "dem": self.wall,
                            "other": max(wall - self.wall, 0.0)},
                "quantities": self.quantities()}

    def write(self, folder: Path) -> None:
        """``dem_series.csv`` and ``bodies.csv`` into ``folder`` (rank 0)."""
        if self.comm.rank == 0:
            write_series(folder / "dem_series.csv", self.rows)
            write_bodies(folder / "bodies.csv", self.bodies)
