"""The driver of a fluid scene (optionally with immersed bodies)::

    mesh (meshing) -> bodies (coupling) -> fluid solver (fluid) -> flow monitor (diagnostics)
    per step:  bodies.before_fluid_step   lambda, cell lists, u_ib      (eqs 3-5, 10)
               solver.step                Navier-Stokes with forcing   (eqs 1-2)
               bodies.after_fluid_step    forces, DEM sub-steps        (eqs 6-9)
               series, fields, body surfaces, checkpoints              (io)

With moving bodies every recorded step also adds a row of momentum and energy
histories (``energy.csv``, ``energy.png``: fdfem.coupling.histories).
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from mpi4py import MPI

from fdfem.ib.colour import BodyOutsideDomain
from fdfem.io.summary import versions
from fdfem.io.surfaces import SurfaceSeries
from fdfem.log import get_logger
from fdfem.scene.config import to_dict
from fdfem.scene.schema import Scene
from fdfem.simulation.stepping import Records, Series, SteppedRun

log = get_logger(__name__)

__all__ = ["Simulation", "DIVERGED"]


DIVERGED = 1e4        # a velocity this many times flow.velocity is a blow-up, not a flow


class Simulation(SteppedRun):
    """A fluid scene (optionally with immersed bodies) ready to run."""

    def __init__(self, scene: Scene, comm: MPI.Comm = MPI.COMM_WORLD) -> None:
        from fdfem.fluid.diagnostics import FlowMonitor
        from fdfem.fluid import make_fluid_solver
        from fdfem.meshing import build_mesh

        t0 = time.perf_counter()
        self.comm = comm
        self.mesh_data = md = build_mesh(scene.mesh, comm)
        if scene.bodies.count and not scene.dem.box:
            from fdfem.dem.population import with_lattice_box
            scene = with_lattice_box(scene, *self._mesh_box(md))   # the lattice fills the mesh
        self.scene = scene
        self.bodies = None
        if scene.body or scene.bodies.count:
            from fdfem.coupling.immersed_bodies import ImmersedBodies
            self.bodies = ImmersedBodies(scene, md)
        self._wall_gaps = self._make_wall_gaps(md)
        forcing = self.bodies.make_forcing if self.bodies is not None else None
        self.solver = make_fluid_solver(md.mesh, md.facet_tags, md.groups, scene, forcing=forcing)
        self.frame = None
        if scene.frame.follow:                      # the mesh translates with the body
            from fdfem.coupling.frame import MovingFrame
            self.frame = MovingFrame(scene, self.bodies, self.solver)
        self.monitor = FlowMonitor(self.solver, scene, md.facet_tags, md.groups,
                                   body_forces=self.bodies.body_force if self.bodies else None)
        self.timings: dict[str, float] = {"setup": time.perf_counter() - t0, "bodies": 0.0,
                                          "output": 0.0}
        self.steps_done = 0
        self.status = "running"
        self.body_rows: list[dict[str, np.ndarray]] = []
        self.history_rows: list[dict[str, np.ndarray]] = []
        self._fluid_energy = None
        if self.bodies is not None and self.bodies.moving:
            from fdfem.coupling.histories import FluidKineticEnergy
            self._fluid_energy = FluidKineticEnergy(self.solver.u, self.bodies.colour.lam,
                                                    scene.fluid.density)
        self._writer = None
        self._surfaces: SurfaceSeries | None = None

    @staticmethod
    def _mesh_box(md) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corner of the mesh's bounding box (collective)."""
        x = md.mesh.geometry.x[:, :md.dim]
        local = np.full((2, md.dim), np.inf)
        if len(x):
            local[0], local[1] = x.min(axis=0), -x.max(axis=0)
        box = np.empty_like(local)
        md.mesh.comm.Allreduce(local, box, op=MPI.MIN)
        return box[0], -box[1]

    def _make_wall_gaps(self, md) -> Any:
        """What measures a free body's gap to each wall group (``gap_<group>`` in
        bodies.csv, for its contact quantities), or None (collective)."""
        from fdfem.coupling.mesh_walls import WallGaps, wall_groups
        from fdfem.dem.integrator import FREE
        if self.bodies is None or self.bodies.dem is None:
            return None
        names = wall_groups(self.scene, md.groups) if self.scene.contact.enabled else []
        if not names or not np.any(self.bodies.rigid.motion == FREE):
            return None
        return WallGaps(md.mesh, md.facet_tags, md.groups, names)

    @property
    def time(self) -> float:
        return self.solver.t

    @property
    def num_steps(self) -> int:
        return 1 if self.scene.time.scheme == "steady" else self.scene.num_steps

    # -- checkpoints -----------------------------------------------------------------------
    def _state_objects(self) -> dict[str, Any]:
        objects: dict[str, Any] = {"solver": self.solver,
                                   "series": Series(self.monitor._series),
                                   "body_rows": Records(self.body_rows)}
        if self._fluid_energy is not None:
            objects["history_rows"] = Records(self.history_rows)
        if self.bodies is not None:
            objects.update(rigid=self.bodies.rigid, dem=self.bodies.dem, coupling=self.bodies,
                           forcing=self.bodies.forcing)
        if self.frame is not None:
            objects["frame"] = self.frame
        return objects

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
            try:
                self._bodies_before()
            except BodyOutsideDomain as err:
                if self.steps_done == 0:
                    raise                   # where the scene put it: bad input (exit 2)
                raise FloatingPointError(self._left_domain(err)) from None
            self.solver.step()
        self._bodies_after(0.0 if steady else self.scene.time.dt)
        self._check_blow_up()

    def _check_final_poses(self) -> None:
        """After the last step no fluid step places the bodies again, so a body that the
        last step took out of the mesh is found here, once the step is recorded
        (collective): a divergence, as in any other step (a run that ended with a disk
        through the floor reported 'done').  The colour function then shows the final
        poses (the fields written at the end)."""
        if self.bodies is None or not self.bodies.moving or self.scene.time.scheme == "steady":
            return
        try:
            self.bodies.colour.update([(s.shape, s.pose) for s in self.bodies.states()])
        except BodyOutsideDomain as err:
            raise FloatingPointError(self._left_domain(err)) from None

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

    def _left_domain(self, err: BodyOutsideDomain) -> str:
        """The one-line divergence message of a body that the motion took out of the
        mesh: which body, when, where, how fast (replicated body state: the same line
        on every rank)."""
        b = self.bodies.names.index(err.body)
        rigid, d = self.bodies.rigid, self.mesh_data.dim
        t = self.bodies.dem.time if self.bodies.dem is not None else self.solver.t
        speed = float(np.linalg.norm(rigid.velocity[b, :d]))
        centre = np.round(rigid.position[b, :d], 6).tolist()
        return (f"the run diverged: body '{err.body}' left the domain at t = {t:.6g} (step "
                f"{self.steps_done}): centre {centre}, surface point "
                f"{np.round(err.point, 6).tolist()} outside the mesh, |v| = {speed:.3g}; "
                "reduce time.dt, raise immersed.virtual_mass or enable contact with the walls")

    def _record(self) -> None:
        if self.scene.time.scheme == "steady" and self.steps_done == 0:
            return                      # a steady run has one state: the solution
        self.monitor.record(self.solver.t)
        if self.bodies is not None:
            row = self.bodies.record(self.solver.t)
            if self.frame is not None:
                self.frame.record(row)
            if self._wall_gaps is not None:
                row.update(self.bodies.wall_gaps(self._wall_gaps))
            self.body_rows.append(row)
            if self._fluid_energy is not None:
                self.history_rows.append(self._history_row(row))

    def _history_row(self, row: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Momentum and energy of the bodies (their true mass and inertia: the DEM's are
        scaled by the virtual mass), the fluid's kinetic energy outside them and the
        smallest gaps, at the time of the body row ``row`` (collective)."""
        from fdfem.coupling.histories import body_history, pair_gaps
        b, r, d = self.bodies, self.bodies.rigid, self.mesh_data.dim
        mass = r.mass / b.mass_factor
        inertia = r.world_inertia() / b.inertia_factor[:, None, None]
        out = {"t": float(row["t"][0]), **body_history(mass, inertia, r.velocity, r.omega, d)}
        out["E_bodies"] = out["E_trans"] + out["E_rot"]
        out["E_fluid"] = self._fluid_energy()
        out["E_total"] = out["E_bodies"] + out["E_fluid"]
        out["min_pair_gap"] = float(pair_gaps(r.position[:, :d], b.radius).min())
        walls = [np.asarray(v) for k, v in row.items() if k.startswith("gap_")]
        out["min_wall_gap"] = float(np.min(walls)) if walls else float("inf")
        return {k: np.asarray(v) for k, v in out.items()}

    def _history_quantities(self) -> dict[str, float]:
        """Of a run with several moving bodies, from its histories: ``min_pair_gap`` and
        ``min_wall_gap`` (m, the smallest over the recorded steps; < 0: an overlap),
        ``E_bodies_max`` (the bodies' largest kinetic energy) and ``E_fluid_final``."""
        if len(self.bodies.names) < 2 or not self.history_rows:
            return {}
        h = self.history()
        return {"min_pair_gap": float(h["min_pair_gap"].min()),
                "min_wall_gap": float(h["min_wall_gap"].min()),
                "E_bodies_max": float(h["E_bodies"].max()),
                "E_fluid_final": float(h["E_fluid"][-1])}

    def history(self) -> dict[str, np.ndarray]:
        """The momentum and energy histories (columns of energy.csv; empty without
        moving bodies)."""
        if not self.history_rows:
            return {}
        return {k: np.array([float(r[k]) for r in self.history_rows]) for k in self.history_rows[0]}

    def _bodies_before(self) -> None:
        if self.bodies is not None:
            t0 = time.perf_counter()
            self.bodies.before_fluid_step(self.solver.u, self.scene.time.dt)
            if self.frame is not None:
                self.frame.before_fluid_step()
            self.timings["bodies"] += time.perf_counter() - t0

    def _bodies_after(self, dt: float) -> None:
        if self.bodies is not None:
            t0 = time.perf_counter()
            self.bodies.walls_at_time(self.solver.t - 0.5 * dt)   # a lid that changes speed
            self.bodies.after_fluid_step(self.solver.forced_velocity, dt)
            if self.frame is not None:
                self.frame.after_bodies()
            self.timings["bodies"] += time.perf_counter() - t0

    # -- output -----------------------------------------------------------------------------
    def _begin(self, folder: Path | None) -> None:
        if folder is None or not self.scene.output.fields:
            return
        from fdfem.compat import XDMFWriter
        self.solver.u.name, self.solver.p.name = "velocity", "pressure"
        self._writer = XDMFWriter(self.comm, folder / "fields.xdmf", self.mesh_data.mesh)
        if self.bodies is not None and self.comm.rank == 0:
            self._surfaces = SurfaceSeries(folder)

    def _after_step(self, folder: Path | None) -> None:
        if self.steps_done == self.num_steps:
            self._check_final_poses()
        every = self.scene.output.fields_every
        if self._writer is not None and every and self.steps_done % every == 0:
            self._write_fields()

    def _end(self, folder: Path | None) -> None:
        if folder is not None and self.comm.rank == 0 and self.history_rows:
            from fdfem.io.tables import write_csv
            history = self.history()
            write_csv(folder / "energy.csv", history)
            if self.scene.output.plots:
                from fdfem.io.plots import plot_series
                shown = ("P_x", "P_y", "P_z", "E_bodies", "E_rot", "E_fluid", "min_pair_gap")
                plot_series(folder / "energy.png", history["t"],
                            {k: history[k] for k in shown if k in history},
                            title=f"{self.scene.name}: momentum and energy (per unit depth in 2D)")
        if folder is not None and self.comm.rank == 0 and self.scene.output.plots and self.body_rows:
            from fdfem.io.plots import plot_body_motion
            series = self.body_series()
            plot_body_motion(folder, series, self.bodies.names)
            if self.frame is not None:
                self.frame.write(folder, series)
            if self.scene.analysis.reference_series:
                from fdfem.coupling.settling_quantities import plot_settling_velocity
                plot_settling_velocity(folder / "settling_velocity.png", series,
                                       self.scene.analysis.reference_series, self.scene.name)
        if self._writer is None:
            return
        every = self.scene.output.fields_every
        if self.status != "diverged" and (not every or self.steps_done % every != 0):
            self._write_fields()             # the final state is always written (if good)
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
        series = self.body_series() if self.bodies is not None else {}   # built once
        if self.bodies is not None:
            quantities.update(self.bodies.quantities(self.solver.u))
            quantities.update(self._motion_quantities(series))
            quantities.update(self._history_quantities())
        if self.frame is not None and self.body_rows:
            quantities.update(self.frame.quantities(series))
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

    def _motion_quantities(self, series: dict[str, np.ndarray]) -> dict[str, float]:
        """t_reversal, omega_*_late (a pinned body) or the contact quantities (a free
        body) of a scene with one body; t_kiss, t_tumble, min_gap of a scene with two
        free round bodies (drafting, kissing, tumbling); from the recorded ``series``
        (``body_series()``)."""
        from fdfem.coupling.body_quantities import pair_quantities, single_body_quantities
        from fdfem.dem.integrator import FREE, MOTIONS
        rigid = self.bodies.rigid
        if len(self.bodies.names) == 2 and np.all(rigid.motion == FREE) and np.all(rigid.round):
            return pair_quantities(series, [float(r) for r in self.bodies.radius])
        if len(self.bodies.names) != 1:
            return {}
        code = int(rigid.motion[0])
        motion = next(name for name, c in MOTIONS.items() if c == code)
        moving = [n for n, bc in self.scene.boundaries.items() if bc.type == "moving_wall"]
        out = single_body_quantities(series, motion, self.scene.analysis.start,
                                     moving, float(self.bodies.radius[0]))
        if self.scene.analysis.reference_series and code == FREE:
            out.update(self._reference_series_quantities(series))
        return out

    def _reference_series_quantities(self, series: dict[str, np.ndarray]) -> dict[str, float]:
        """v_peak, t_floor, rms_error_v of the one free body against
        ``analysis.reference_series`` (fdfem.coupling.settling_quantities)."""
        from fdfem.coupling.settling_quantities import floor_settling_quantities
        from fdfem.dem.population import collision_zone
        fluid = self.scene.fluid
        return floor_settling_quantities(
            series, float(self.bodies.radius[0]), collision_zone(self.scene),
            self.scene.analysis.reference_series, fluid.density, fluid.viscosity * fluid.density)

    def series(self) -> dict[str, np.ndarray]:
        return self.monitor.series()

    def body_series(self) -> dict[str, np.ndarray]:
        """Per-body rows of every recorded time, stacked (for bodies.csv)."""
        if not self.body_rows:
            return {}
        return {k: np.concatenate([r[k] for r in self.body_rows]) for k in self.body_rows[0]}
