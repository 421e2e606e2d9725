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
from typing import Any, Callable

import numpy as np
from mpi4py import MPI

from .config import ConfigError, to_dict
from .log import ProgressBar, get_logger
from .output import (ResultsFolder, SurfaceSeries, cost_report, plot_series, versions,
                     write_csv, write_json)
from .scene import Scene

log = get_logger(__name__)

__all__ = ["Simulation", "run_scene"]


class _SteppedRun:
    """The loop every run shares: steps with a progress bar, checkpoints every N steps,
    Ctrl-C/SIGTERM ending all ranks at the same step with a final checkpoint.

    Subclasses provide ``scene``, ``comm``, ``steps_done``, ``time`` (simulated time),
    ``_advance()`` (one step), ``_record()``, ``_state_objects()``, ``_meta()`` /
    ``_restore_meta(meta)`` and may override ``_begin``/``_end``/``_after_step``."""

    scene: Scene
    comm: MPI.Comm
    steps_done: int
    status: str

    @property
    def num_steps(self) -> int:
        return self.scene.num_steps

    def checkpoint(self, folder: Path) -> None:
        """Write the complete state into ``folder`` (collective)."""
        from .checkpoint import save_checkpoint
        meta = {"scene": self.scene.name, "t": self.time, "steps": self.steps_done, **self._meta()}
        objects = {**self._state_objects(), "run": _Counters(self)}
        save_checkpoint(folder, self.comm, objects, meta)

    def restore(self, folder: Path) -> None:
        """Continue from a checkpoint written by :meth:`checkpoint` (same scene and ranks)."""
        from .checkpoint import load_checkpoint, restore_object_state
        state, meta = load_checkpoint(folder, self.comm)
        if meta.get("scene") != self.scene.name:
            raise ConfigError(f"checkpoint '{folder}' is of scene '{meta.get('scene')}', "
                              f"not '{self.scene.name}'")
        counters = _Counters(self)
        for prefix, entry in {**self._state_objects(), "run": counters}.items():
            obj = entry[0] if isinstance(entry, tuple) else entry
            if obj is not None:
                restore_object_state(obj, prefix, state)
        counters.apply(self)
        self._restore_meta(meta)
        log.info("restarted from %s at t = %.6g (step %d)", folder, self.time, self.steps_done)

    def run(self, folder: Path | None = None, progress: bool = True,
            checkpoint_every: int = 0,
            on_step: Callable[[Any], None] | None = None) -> dict[str, Any]:
        """Run to the end, writing into ``folder`` (if given); return the summary.  Ctrl-C
        ends the loop cleanly: a final checkpoint is written (with a folder) and the
        summary says ``"status": "interrupted"``.

        ``on_step(run)``, if given, is called with this object after every step (once
        ``steps_done`` is counted and the step's series row and fields are written), on
        every rank: for tests, plots and benchmarks that look at the state as it goes."""
        wall0 = time.perf_counter()
        self._begin(folder)
        stop = _StopRequest()
        try:
            self._loop(folder, progress, checkpoint_every, stop, on_step)
            self.status = "completed"
        except KeyboardInterrupt:
            self.status = "interrupted"
            log.warning("interrupted at t = %.6g; writing a final checkpoint and the summary",
                        self.time)
            if folder is not None:
                self.checkpoint(folder / "checkpoint")
        finally:
            stop.release()
        self._end(folder)
        return self._summary(time.perf_counter() - wall0)

    def _loop(self, folder, progress: bool, checkpoint_every: int, stop: "_StopRequest",
              on_step: Callable[[Any], None] | None = None) -> None:
        bar = ProgressBar(self.scene.time.t_end, self.scene.name, enabled=progress)
        if self.steps_done == 0:
            self._record()
        while self.steps_done < self.num_steps:
            self._advance()
            self.steps_done += 1
            last = self.steps_done == self.num_steps
            if self.steps_done % self.scene.output.series_every == 0 or last:
                self._record()
            self._after_step(folder)
            if on_step is not None:
                on_step(self)
            if folder is not None and checkpoint_every and \
                    self.steps_done % checkpoint_every == 0 and not last:
                self.checkpoint(folder / "checkpoint")
            bar.update(self.time)
            if self.comm.allreduce(stop.requested, op=MPI.LOR):
                bar.close()
                raise KeyboardInterrupt
        bar.close()

    def _begin(self, folder: Path | None) -> None:
        pass

    def _end(self, folder: Path | None) -> None:
        pass

    def _after_step(self, folder: Path | None) -> None:
        pass


DIVERGED = 1e4        # a velocity this many times flow.velocity is a blow-up, not a flow


class Simulation(_SteppedRun):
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
        self._writer = None
        self._surfaces: SurfaceSeries | None = None

    @property
    def time(self) -> float:
        return self.solver.t

    @property
    def num_steps(self) -> int:
        return 1 if self.scene.time.scheme == "steady" else self.scene.num_steps

    # -- checkpoints -----------------------------------------------------------------------
    def _state_objects(self) -> dict[str, Any]:
        # (object, its arrays belong to this rank's part of the mesh, arrays to keep anyway)
        objects: dict[str, Any] = {"solver": (self.solver, True, ())}
        if self.bodies is not None:
            objects.update(rigid=self.bodies.rigid, dem=self.bodies.dem, coupling=self.bodies,
                           forcing=(self.bodies.forcing, True, ("_previous_momentum",)))
        return objects

    def _meta(self) -> dict:
        return {"series": {k: list(v) for k, v in self.monitor.series().items()},
                "body_rows": [{k: v.tolist() for k, v in r.items()} for r in self.body_rows]}

    def _restore_meta(self, meta: dict) -> None:
        self.monitor._series = {k: list(v) for k, v in meta["series"].items()}
        self.body_rows = [{k: np.asarray(v) for k, v in r.items()} for r in meta["body_rows"]]

    # -- one step ---------------------------------------------------------------------------
    def _advance(self) -> None:
        steady = self.scene.time.scheme == "steady"
        if steady and self.bodies is not None:
            t0 = time.perf_counter()
            self.newton_iterations = self.bodies.solve_steady(self.solver)
            self.timings["bodies"] += time.perf_counter() - t0
        elif steady:
            self.newton_iterations = self.solver.solve_steady()
        else:
            self._bodies_before()
            self.solver.step()
        self._bodies_after(0.0 if steady else self.scene.time.dt)
        self._check_blow_up()

    def _check_blow_up(self) -> None:
        """Stop a diverged run (collective): a velocity that is not finite or above
        DIVERGED x flow.velocity, on any rank, ends the run on every rank."""
        u = self.solver.u.x.array
        local = np.array([np.abs(u).max() if len(u) else 0.0])
        if not np.isfinite(local[0]):
            local[0] = np.inf
        peak = np.zeros(1)
        self.comm.Allreduce(local, peak, op=MPI.MAX)
        limit = DIVERGED * self.scene.flow.velocity
        if not peak[0] <= limit:
            raise FloatingPointError(
                f"the flow diverged at t = {self.solver.t:.6g}: max |u| = {peak[0]:.3g} > "
                f"{DIVERGED:g} x flow.velocity; reduce time.dt, refine the mesh, raise "
                "immersed.reconstruction_order or set numerics.supg = true")

    def _record(self) -> None:
        if self.scene.time.scheme == "steady" and self.steps_done == 0:
            return                      # a steady run has one state: the solution
        self.monitor.record(self.solver.t)
        if self.bodies is not None:
            self.body_rows.append(self.bodies.record(self.solver.t))

    def _bodies_before(self) -> None:
        if self.bodies is not None:
            t0 = time.perf_counter()
            self.bodies.before_fluid_step(self.solver.u, self.scene.time.dt)
            self.timings["bodies"] += time.perf_counter() - t0

    def _bodies_after(self, dt: float) -> None:
        if self.bodies is not None:
            t0 = time.perf_counter()
            self.bodies.after_fluid_step(self.solver.forced_velocity, dt)
            self.timings["bodies"] += time.perf_counter() - t0

    # -- output -----------------------------------------------------------------------------
    def _begin(self, folder: Path | None) -> None:
        if folder is None or not self.scene.output.fields:
            return
        from .compat import XDMFWriter
        self.solver.u.name, self.solver.p.name = "velocity", "pressure"
        self._writer = XDMFWriter(self.comm, folder / "fields.xdmf", self.mesh_data.mesh)
        if self.bodies is not None and self.comm.rank == 0:
            self._surfaces = SurfaceSeries(folder)

    def _after_step(self, folder: Path | None) -> None:
        every = self.scene.output.fields_every
        if self._writer is not None and every and self.steps_done % every == 0:
            self._write_fields()

    def _end(self, folder: Path | None) -> None:
        if self._writer is None:
            return
        every = self.scene.output.fields_every
        if not every or self.steps_done % every != 0:
            self._write_fields()             # the final state is always written
        self._writer.close()

    def _write_fields(self) -> None:
        t0 = time.perf_counter()
        fields = [self.solver.u, self.solver.p]
        if self.bodies is not None:
            fields.append(self.bodies.colour.lam)
        self._writer.write(fields, self.solver.t)
        if self.bodies is not None:
            world = self.bodies.surfaces()
            if self._surfaces is not None:
                self._surfaces.write(self.solver.t, world)
        self.timings["output"] += time.perf_counter() - t0

    def _summary(self, wall: float) -> dict[str, Any]:
        timings = dict(self.timings)
        for k, v in self.solver.timings.items():
            timings[k] = timings.get(k, 0.0) + v
        wall += timings["setup"]          # wall time of the whole run, set-up included
        timings["other"] = max(wall - sum(timings.values()), 0.0)
        quantities = self.monitor.quantities()
        if self.bodies is not None:
            quantities.update(self.bodies.quantities(self.solver.u))
        steady = self.scene.time.scheme == "steady"
        return {
            "scene": self.scene.name,
            "status": self.status,
            "scene_as_run": to_dict(self.scene),
            "versions": versions(),
            "ranks": self.comm.size,
            "dofs": self.solver.num_dofs,
            "cells": self.comm.allreduce(
                self.mesh_data.mesh.topology.index_map(self.mesh_data.dim).size_local),
            "steps": getattr(self, "newton_iterations", 0) if steady else self.steps_done,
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


class DemSimulation(_SteppedRun):
    """A DEM-only scene (no mesh, no fluid): ``fdfem.dem.DemScene`` in the shared loop."""

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> None:
        from .dem import DemScene
        if comm.size > 1:
            log.warning("a DEM-only scene runs serially; ranks > 0 repeat the work of rank 0")
        t0 = time.perf_counter()
        self.scene, self.comm = scene, comm
        self.dem = DemScene(scene)
        self.setup = time.perf_counter() - t0
        self.steps_done = 0
        self.status = "running"

    @property
    def time(self) -> float:
        return self.dem.t

    def _advance(self) -> None:
        self.dem.step()

    def _record(self) -> None:
        pass                            # DemScene keeps its own series rows

    def _state_objects(self) -> dict[str, Any]:
        return {"dem_system": self.dem.system, "bodies": self.dem.bodies, "dem_scene": self.dem}

    def _meta(self) -> dict:
        return {}

    def _restore_meta(self, meta: dict) -> None:
        pass

    def _summary(self, wall: float) -> dict[str, Any]:
        return {"scene": self.scene.name, "status": self.status,
                "scene_as_run": to_dict(self.scene), "versions": versions(),
                "ranks": self.comm.size, "steps": self.steps_done, "t": self.dem.t,
                "wall_time": wall + self.setup,
                "timings": {"setup": self.setup, "dem": self.dem.wall,
                            "other": max(wall - self.dem.wall, 0.0)},
                "quantities": self.dem.quantities()}

    def write(self, folder: Path) -> None:
        if self.comm.rank == 0:
            self.dem.write(folder)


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
    """The loop counter of a run, as an object the checkpoint can save."""

    def __init__(self, run: "_SteppedRun") -> None:
        self.steps_done = np.asarray(run.steps_done)

    def apply(self, run: "_SteppedRun") -> None:
        run.steps_done = int(self.steps_done)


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
        sim = Simulation(scene, comm) if scene.has_fluid else DemSimulation(scene, comm)
        if restart is not None:
            sim.restore(_checkpoint_folder(Path(restart)))
        summary = sim.run(folder.path if folder else None, progress=progress,
                          checkpoint_every=checkpoint_every)
        series = sim.series() if scene.has_fluid else {}
        body_series = sim.body_series() if scene.has_fluid else {}
        if folder is not None and not scene.has_fluid:
            sim.write(folder.path)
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
