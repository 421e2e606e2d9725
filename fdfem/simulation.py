"""The coupling: one scene run from mesh to summary.

:class:`Simulation` wires the pieces together and owns the time loop::

    mesh (meshing) -> fluid solver (fluid) -> flow monitor (diagnostics)
    per step:  bodies -> colour function and u_ib (colour, fictitious)
               -> fluid step -> hydrodynamic forces (eq. 7) -> DEM sub-steps (dem)
               -> series, fields, body surfaces (output)

A scene without a mesh is DEM-only (``fdfem.dem.run_dem_scene``); a scene without
bodies has no fictitious domain; a scene with one body and no walls to touch has no
contact search.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from .config import to_dict
from .log import ProgressBar, get_logger
from .output import ResultsFolder, cost_report, plot_series, versions, write_csv, write_json
from .scene import Scene

log = get_logger(__name__)

__all__ = ["Simulation", "run_scene"]


class Simulation:
    """A fluid scene (optionally with immersed bodies) ready to run."""

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> None:
        from .diagnostics import FlowMonitor
        from .fluid import make_fluid_solver
        from .meshing import build_mesh

        t0 = time.perf_counter()
        self.scene = scene
        self.comm = comm
        self.mesh_data = build_mesh(scene.mesh, comm)
        md = self.mesh_data
        self.solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene, forcing=None)
        self.monitor = FlowMonitor(self.solver, scene, md.facet_tags, md.groups)
        self.timings: dict[str, float] = {"setup": time.perf_counter() - t0}
        self.steps_done = 0

    # -- the loop --------------------------------------------------------------------
    def run(self, folder: Path | None = None, progress: bool = True) -> dict[str, Any]:
        """Run to the end; write fields into ``folder`` (if given); return the summary."""
        scene, solver = self.scene, self.solver
        wall0 = time.perf_counter()
        writer = self._field_writer(folder)
        if scene.time.scheme == "steady":
            iterations = solver.solve_steady()
            self.monitor.record(solver.t)
            self.steps_done = iterations
        else:
            bar = ProgressBar(scene.time.t_end, scene.name, enabled=progress)
            every = scene.output.fields_every
            for n in range(scene.num_steps):
                solver.step()
                self.steps_done += 1
                if n % scene.output.series_every == 0 or n == scene.num_steps - 1:
                    self.monitor.record(solver.t)
                if writer is not None and every and (n + 1) % every == 0:
                    writer.write([solver.u, solver.p], solver.t)
                bar.update(solver.t)
                if not np.isfinite(solver.u.x.array).all():
                    raise FloatingPointError(f"the velocity is not finite at t = {solver.t:.6g}")
            bar.close()
        if writer is not None:
            if not scene.output.fields_every or scene.time.scheme == "steady":
                writer.write([solver.u, solver.p], solver.t)
            writer.close()
        wall = time.perf_counter() - wall0
        return self._summary(wall)

    def _field_writer(self, folder: Path | None):
        if folder is None or not self.scene.output.fields:
            return None
        from .compat import XDMFWriter
        self.solver.u.name, self.solver.p.name = "velocity", "pressure"
        return XDMFWriter(self.comm, folder / "fields.xdmf", self.mesh_data.mesh)

    def _summary(self, wall: float) -> dict[str, Any]:
        timings = dict(self.timings)
        for k, v in self.solver.timings.items():
            timings[k] = timings.get(k, 0.0) + v
        accounted = sum(v for k, v in timings.items() if k != "setup")
        timings["other"] = max(wall - accounted, 0.0)
        return {
            "scene": self.scene.name,
            "scene_as_run": to_dict(self.scene),
            "versions": versions(),
            "ranks": self.comm.size,
            "dofs": self.solver.num_dofs,
            "cells": self.comm.allreduce(
                self.mesh_data.mesh.topology.index_map(self.mesh_data.dim).size_local),
            "steps": self.steps_done,
            "wall_time": wall,
            "time_per_step": wall / max(self.steps_done, 1),
            "timings": timings,
            "quantities": self.monitor.quantities(),
        }

    def series(self) -> dict[str, np.ndarray]:
        return self.monitor.series()


def run_scene(scene: Scene, out: Path | str | None = None, *, overwrite: bool = False,
              progress: bool = True, comm: MPI.Comm = MPI.COMM_WORLD) -> dict[str, Any]:
    """Run ``scene``; with ``out``, write summary.json, series.csv, fields and plots there.

    Returns the summary (the same dict on every rank).  The folder appears only when
    the run has finished (it is written as ``out.partial`` first).
    """
    folder = ResultsFolder(out, comm.rank, overwrite) if out is not None else None
    if folder is not None:
        folder.prepare()
        comm.barrier()
    try:
        if scene.has_fluid:
            sim = Simulation(scene, comm)
            summary = sim.run(folder.path if folder else None, progress=progress)
            series = sim.series()
        else:
            from .dem import run_dem_scene
            t0 = time.perf_counter()
            path = folder.path if folder else None
            quantities = run_dem_scene(scene, path)
            wall = time.perf_counter() - t0
            summary = {"scene": scene.name, "scene_as_run": to_dict(scene), "versions": versions(),
                       "ranks": comm.size, "wall_time": wall, "quantities": quantities}
            series = {}
        if folder is not None and comm.rank == 0:
            _write_results(folder.path, scene, summary, series)
        if folder is not None:
            comm.barrier()
            folder.commit()
    except BaseException:
        if folder is not None:
            folder.abort()
        raise
    return summary


def _write_results(path: Path, scene: Scene, summary: dict, series: dict[str, np.ndarray]) -> None:
    """summary.json, series.csv, report.txt and a plot of the series (rank 0)."""
    write_json(path / "summary.json", summary)
    if series and "t" in series and len(series["t"]):
        write_csv(path / "series.csv", series)
        if scene.output.plots:
            plot_series(path / "series.png", series["t"], series, title=scene.name)
    report = [f"fdfem run of scene '{scene.name}' on {summary['ranks']} rank(s)"]
    if "timings" in summary:
        report.append(cost_report(summary["timings"], summary["wall_time"], summary.get("steps", 0)))
    report.append("quantities:")
    report += [f"  {k} = {v}" for k, v in summary["quantities"].items()]
    (path / "report.txt").write_text("\n".join(report) + "\n")
