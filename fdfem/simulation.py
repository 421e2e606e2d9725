"""The time loop of one scene, from mesh to summary.

:class:`Simulation` wires the pieces together::

    mesh (meshing) -> bodies (coupling) -> fluid solver (fluid) -> flow monitor (diagnostics)
    per step:  bodies.before_fluid_step   lambda, cell lists, u_ib      (eqs 3-5, 10)
               solver.step                Navier-Stokes with forcing   (eqs 1-2)
               bodies.after_fluid_step    forces, DEM sub-steps        (eqs 6-9)
               series, fields, body surfaces, checkpoints              (output, checkpoint)

A scene without a mesh is DEM-only (``fdfem.dem``); a scene without bodies has no
fictitious domain.  ``run_scene`` adds the results folder: written as ``DIR.partial``
and renamed when complete; on Ctrl-C a final checkpoint and a summary marked
``"status": "interrupted"`` are written, so the run can be continued with ``--restart``.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from .config import ConfigError, to_dict
from .log import ProgressBar, get_logger
from .output import (ResultsFolder, SurfaceSeries, cost_report, plot_series, versions,
                     write_csv, write_json)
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
        self.mesh_data = md = build_mesh(scene.mesh, comm)
        self.bodies = None
        if scene.body or scene.bodies.count:
            from .coupling import ImmersedBodies
            self.bodies = ImmersedBodies(scene, md)
        forcing = self.bodies.make_forcing if self.bodies is not None else None
        self.solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene, forcing=forcing)
        self.monitor = FlowMonitor(self.solver, scene, md.facet_tags, md.groups,
                                   body_forces=self.bodies.body_force if self.bodies else None)
        self.timings: dict[str, float] = {"setup": time.perf_counter() - t0, "bodies": 0.0,
                                          "output": 0.0}
        self.steps_done = 0
        self.status = "running"
        self.body_rows: list[dict[str, np.ndarray]] = []

    # -- state for checkpoints ------------------------------------------------------------
    def _state_objects(self) -> dict[str, Any]:
        objects: dict[str, Any] = {"solver": self.solver, "simulation": _Counters(self)}
        if self.bodies is not None:
            objects.update(rigid=self.bodies.rigid, dem=self.bodies.dem,
                           forcing=self.bodies.forcing, coupling=self.bodies)
        return objects

    def checkpoint(self, folder: Path) -> None:
        """Write the complete state into ``folder`` (collective)."""
        from .checkpoint import save_checkpoint
        meta = {"scene": self.scene.name, "t": self.solver.t, "steps": self.steps_done,
                "series": {k: list(v) for k, v in self.monitor.series().items()},
                "body_rows": [{k: v.tolist() for k, v in r.items()} for r in self.body_rows]}
        save_checkpoint(folder, self.comm, self._state_objects(), meta)

    def restore(self, folder: Path) -> None:
        """Continue from a checkpoint written by :meth:`checkpoint` (same scene and ranks)."""
        from .checkpoint import load_checkpoint, restore_object_state
        state, meta = load_checkpoint(folder, self.comm)
        if meta.get("scene") != self.scene.name:
            raise ConfigError(f"checkpoint '{folder}' is of scene '{meta.get('scene')}', "
                              f"not '{self.scene.name}'")
        counters = _Counters(self)
        for prefix, obj in self._state_objects().items():
            if obj is not None:
                restore_object_state(counters if prefix == "simulation" else obj, prefix, state)
        counters.apply(self)
        self.monitor._series = {k: list(v) for k, v in meta["series"].items()}
        self.body_rows = [{k: np.asarray(v) for k, v in r.items()} for r in meta["body_rows"]]
        log.info("restarted from %s at t = %.6g (step %d)", folder, self.solver.t, self.steps_done)

    # -- the loop ------------------------------------------------------------------------
    def run(self, folder: Path | None = None, progress: bool = True,
            checkpoint_every: int = 0) -> dict[str, Any]:
        """Run to the end; write fields and checkpoints into ``folder`` (if given) and
        return the summary.  Ctrl-C ends the loop cleanly: a final checkpoint is written
        (with a folder) and the summary says ``"status": "interrupted"``."""
        scene, solver = self.scene, self.solver
        wall0 = time.perf_counter()
        writer = self._field_writer(folder)
        surfaces = SurfaceSeries(folder) if folder is not None and self.bodies is not None \
            and self.comm.rank == 0 else None
        stop = _StopRequest()
        try:
            if scene.time.scheme == "steady":
                self._bodies_before()
                self.steps_done = solver.solve_steady()
                self._bodies_after(0.0)
                self._record()
            else:
                self._time_loop(folder, writer, surfaces, progress, checkpoint_every, stop)
            self.status = "completed"
        except KeyboardInterrupt:
            self.status = "interrupted"
            log.warning("interrupted at t = %.6g; writing a final checkpoint and the summary",
                        solver.t)
            if folder is not None:
                self.checkpoint(folder / "checkpoint")
        finally:
            stop.release()
        if writer is not None:
            if not scene.output.fields_every or scene.time.scheme == "steady" or \
                    self.status == "interrupted":
                self._write_fields(writer, surfaces)
            writer.close()
        wall = time.perf_counter() - wall0
        return self._summary(wall)

    def _time_loop(self, folder, writer, surfaces, progress: bool, checkpoint_every: int,
                   stop: "_StopRequest") -> None:
        scene, solver = self.scene, self.solver
        bar = ProgressBar(scene.time.t_end, scene.name, enabled=progress)
        every = scene.output.fields_every
        dt = scene.time.dt
        if self.steps_done == 0:
            self._record()
        for n in range(self.steps_done, scene.num_steps):
            self._bodies_before()
            solver.step()
            self._bodies_after(dt)
            self.steps_done = n + 1
            if self.steps_done % scene.output.series_every == 0 or n == scene.num_steps - 1:
                self._record()
            if writer is not None and every and self.steps_done % every == 0:
                self._write_fields(writer, surfaces)
            if folder is not None and checkpoint_every and self.steps_done % checkpoint_every == 0 \
                    and self.steps_done < scene.num_steps:
                self.checkpoint(folder / "checkpoint")
            bar.update(solver.t)
            if self.comm.allreduce(stop.requested, op=MPI.LOR):
                bar.close()
                raise KeyboardInterrupt
            if not np.isfinite(solver.u.x.array).all():
                raise FloatingPointError(f"the velocity is not finite at t = {solver.t:.6g}; "
                                         "reduce time.dt or refine the mesh")
        bar.close()

    def _record(self) -> None:
        self.monitor.record(self.solver.t)
        if self.bodies is not None:
            self.body_rows.append(self.bodies.record(self.solver.t))

    def _bodies_before(self) -> None:
        if self.bodies is not None:
            t0 = time.perf_counter()
            self.bodies.before_fluid_step(self.solver.u)
            self.timings["bodies"] += time.perf_counter() - t0

    def _bodies_after(self, dt: float) -> None:
        if self.bodies is not None:
            t0 = time.perf_counter()
            self.bodies.after_fluid_step(self.solver.u, dt)
            self.timings["bodies"] += time.perf_counter() - t0

    def _field_writer(self, folder: Path | None):
        if folder is None or not self.scene.output.fields:
            return None
        from .compat import XDMFWriter
        self.solver.u.name, self.solver.p.name = "velocity", "pressure"
        return XDMFWriter(self.comm, folder / "fields.xdmf", self.mesh_data.mesh)

    def _write_fields(self, writer, surfaces: SurfaceSeries | None) -> None:
        t0 = time.perf_counter()
        fields = [self.solver.u, self.solver.p]
        if self.bodies is not None:
            fields.append(self.bodies.colour.lam)
        writer.write(fields, self.solver.t)
        if self.bodies is not None:
            world = self.bodies.surfaces()
            if surfaces is not None:
                surfaces.write(self.solver.t, world)
        self.timings["output"] += time.perf_counter() - t0

    def _summary(self, wall: float) -> dict[str, Any]:
        timings = dict(self.timings)
        for k, v in self.solver.timings.items():
            timings[k] = timings.get(k, 0.0) + v
        wall += timings["setup"]          # wall time of the whole run, set-up included
        timings["other"] = max(wall - sum(timings.values()), 0.0)
        quantities = self.monitor.quantities()
        if self.bodies is not None:
            quantities.update(self.bodies.quantities())
        return {
            "scene": self.scene.name,
            "status": self.status,
            "scene_as_run": to_dict(self.scene),
            "versions": versions(),
            "ranks": self.comm.size,
            "dofs": self.solver.num_dofs,
            "cells": self.comm.allreduce(
                self.mesh_data.mesh.topology.index_map(self.mesh_data.dim).size_local),
            "steps": self.steps_done,
            "t": self.solver.t,
            "wall_time": wall,
            "time_per_step": wall / max(self.steps_done, 1),
            "timings": timings,
            "quantities": quantities,
        }

    def series(self) -> dict[str, np.ndarray]:
        return self.monitor.series()

    def body_series(self) -> dict[str, np.ndarray]:
        """Per-body rows of every recorded time, stacked (for bodies.csv)."""
        if not self.body_rows:
            return {}
        return {k: np.concatenate([r[k] for r in self.body_rows]) for k in self.body_rows[0]}


class _StopRequest:
    """Turns Ctrl-C / SIGTERM into a flag that every rank checks after each step, so
    that all ranks stop at the same step (a KeyboardInterrupt in the middle of a
    collective call would leave the others waiting)."""

    def __init__(self) -> None:
        import signal
        import threading
        self.requested = False
        self._old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        if self.requested:           # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        self.requested = True

    def release(self) -> None:
        import signal
        for sig, old in self._old.items():
            signal.signal(sig, old)


class _Counters:
    """The loop counters of a Simulation, as an object the checkpoint can save."""

    def __init__(self, sim: Simulation) -> None:
        self.steps_done = np.asarray(sim.steps_done)

    def apply(self, sim: Simulation) -> None:
        sim.steps_done = int(self.steps_done)


def run_scene(scene: Scene, out: Path | str | None = None, *, overwrite: bool = False,
              progress: bool = True, checkpoint_every: int = 0, restart: Path | str | None = None,
              comm: MPI.Comm = MPI.COMM_WORLD) -> dict[str, Any]:
    """Run ``scene``; with ``out``, write summary.json, series.csv, fields, plots there.

    ``restart``: a results folder (or its checkpoint folder) to continue from.
    Returns the summary (the same dict on every rank).  The folder appears only when
    the run has finished or was interrupted with Ctrl-C (then with a checkpoint).
    """
    folder = ResultsFolder(out, comm.rank, overwrite) if out is not None else None
    if folder is not None:
        folder.prepare()
        comm.barrier()
    try:
        if scene.has_fluid:
            sim = Simulation(scene, comm)
            if restart is not None:
                sim.restore(_checkpoint_folder(Path(restart)))
            summary = sim.run(folder.path if folder else None, progress=progress,
                              checkpoint_every=checkpoint_every)
            series, body_series = sim.series(), sim.body_series()
        else:
            if restart is not None:
                raise ConfigError("--restart is not available for DEM-only scenes yet")
            from .dem import run_dem_scene
            t0 = time.perf_counter()
            quantities = run_dem_scene(scene, folder.path if folder else Path("."))
            summary = {"scene": scene.name, "status": "completed", "scene_as_run": to_dict(scene),
                       "versions": versions(), "ranks": comm.size,
                       "wall_time": time.perf_counter() - t0, "quantities": quantities}
            series, body_series = {}, {}
        if folder is not None and comm.rank == 0:
            _write_results(folder.path, scene, summary, series, body_series)
        if folder is not None:
            comm.barrier()
            folder.commit()
            comm.barrier()      # every rank returns only when the folder is in place
    except BaseException:
        if folder is not None:
            folder.abort()
        raise
    return summary


def _checkpoint_folder(path: Path) -> Path:
    for cand in (path / "checkpoint", path):
        if (cand / "meta.json").is_file():
            return cand
    raise ConfigError(f"--restart {path}: no checkpoint there (run with --checkpoint-every N)")


def _write_results(path: Path, scene: Scene, summary: dict, series: dict[str, np.ndarray],
                   body_series: dict[str, np.ndarray]) -> None:
    """summary.json, series.csv, bodies.csv, report.txt and plots (rank 0)."""
    write_json(path / "summary.json", summary)
    if series and "t" in series and len(series["t"]):
        write_csv(path / "series.csv", series)
        if scene.output.plots:
            plot_series(path / "series.png", series["t"], series, title=scene.name)
    if body_series:
        write_csv(path / "bodies.csv", body_series)
    report = [f"fdfem run of scene '{scene.name}' on {summary['ranks']} rank(s): "
              f"{summary['status']}"]
    if "timings" in summary:
        report.append(cost_report(summary["timings"], summary["wall_time"], summary.get("steps", 0)))
    report.append("quantities:")
    report += [f"  {k} = {v}" for k, v in summary["quantities"].items()]
    (path / "report.txt").write_text("\n".join(report) + "\n")
