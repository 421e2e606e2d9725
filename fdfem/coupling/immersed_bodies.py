"""Bodies in a flow: the four-way coupling of HFDIB and DEM for one fluid mesh.

:class:`ImmersedBodies` holds, for the bodies of a scene, their body-frame shapes
(``fdfem.shapes``), their rigid-body state (``fdfem.dem.rigid``), the colour function
(``fdfem.ib.colour``), the forcing (``fdfem.ib.forcing``) and, when anything can move,
the DEM system (``fdfem.dem.system``) with the mesh's walls
(``fdfem.coupling.mesh_walls``).

One fluid step of the explicit (staggered) coupling::

    before_fluid_step(u^n):  poses x^n -> lambda, cell lists (eqs 2, 10) -> u_ib (eqs 3-5)
    fluid step with the forcing (eqs 1-2)                      -> u^{n+1}
    after_fluid_step(u^{n+1}): F_h, T_h (eq. 7) + buoyancy -> DEM sub-steps (eqs 6, 8, 9)

When every body is fixed or prescribed (``kinematic``), the flow cannot change the
motion: the bodies are moved to x^{n+1} first and the forcing drives u^{n+1} to the
velocity at t^{n+1}, with no lag of a step.

Only what a scene needs is built: fixed bodies get their colour function once and no
DEM; a single body with no walls to hit gets no contact search (``DemSystem`` decides);
a pinned body (``motion = "axis"``) integrates one rotation.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np
from mpi4py import MPI

from fdfem.scene.config import ConfigError
from fdfem.log import get_logger

if TYPE_CHECKING:  # pragma: no cover
    from fdfem.coupling.mesh_walls import WallGaps
    from fdfem.ib.forcing import ImmersedForcing
    from fdfem.meshing import MeshData
    from fdfem.scene.schema import Scene

log = get_logger(__name__)

__all__ = ["ImmersedBodies"]


class ImmersedBodies:
    """The bodies of a fluid scene and everything that couples them to the flow."""

    def __init__(self, scene: "Scene", mesh_data: "MeshData") -> None:
        from fdfem.ib.colour import ColourField
        from fdfem.dem.contact_law import ContactModel
        from fdfem.dem.population import build_bodies, collision_zone
        from fdfem.dem.system import DemSystem
        from fdfem.shapes.factory import make_shape

        self.scene = scene
        self.dim = dim = mesh_data.dim
        self.density = scene.fluid.density
        base = Path(scene.source).parent if scene.source else None
        configs = self._body_configs(scene)
        sdf = scene.immersed.signed_distance_cells
        self.names = [n for n, _ in configs]
        self.shapes = [make_shape(cfg, dim, name, sdf_cells=sdf, base_dir=base) for name, cfg in configs]
        self.rigid = build_bodies(scene, dim, shapes=self.shapes)
        self.volumes = np.array([s.mass_properties(1.0)[0] for s in self.shapes])
        # the bodies' own radii (the DEM's rigid.radius of a disk includes half the collision zone)
        self.radius = np.array([float(s.bounding_radius) for s in self.shapes])
        self.colour = ColourField(mesh_data.mesh, scene.immersed)
        self.forcing = None               # made by make_forcing on the solver's V
        self.pressure_force = None        # projection: the change of the free bodies' pressure force
        from fdfem.dem.rigid import AXIS, FIXED, FREE
        self.moving = bool(np.any(self.rigid.motion != FIXED))
        # bodies whose motion the flow sets (their internal fluid is treated implicitly)
        self.responsive = (self.rigid.motion == FREE) | (self.rigid.motion == AXIS)
        self.kinematic = not bool(self.responsive.any())
        self._states: tuple[bytes, list] | None = None    # the last states() and its key
        self.mass_factor = self._virtual_mass()
        self.dem = None
        self.contact_walls: list = []     # what the DEM's walls come from (at_time: moving lids)
        # the DEM's collision zone (checked once): the contact walls, the forcing's gap
        # release and the squeeze dashpot's walls all use it
        self.collision_zone = collision_zone(scene) if self.moving else 0.0
        if self.moving:
            self.contact_walls = self._contact_walls(scene, mesh_data, self.collision_zone)
            walls = [p for w in self.contact_walls for p in getattr(w, "planes", [w])]
            # split across the ranks from dem.split_min_bodies bodies per rank; either way
            # every rank ends each advance with every body's state
            self.dem = DemSystem(self.rigid, ContactModel.from_config(scene.contact), walls,
                                 scene.gravity, comm=mesh_data.mesh.comm,
                                 split_min_bodies=scene.dem.split_min_bodies)
        self.peak_speed = np.zeros(len(self.names))   # max |v| over the recorded steps
        self.hydro_force = np.zeros((len(self.names), 3))
        self.hydro_torque = np.zeros((len(self.names), 3))
        self._placed = False
        self.fixed_colour = False         # True: lambda once (a mesh that follows the body)
        self.cells = None                 # each body's cells (BodyCells) at the last colour update
        self.all_cells = None             # the same concatenated (AllBodyCells)
        # seconds summed over the run (bench/bench_immersed.py): colour function and cell
        # lists, u_ib (eqs 3-5), forces (eq. 7); the DEM part and the steady fixed point
        # are not split out (the driver's timings["bodies"] has the whole)
        self.timings = {"colour": 0.0, "reconstruction": 0.0, "forces": 0.0}

    @staticmethod
    def _contact_walls(scene, mesh_data, zone: float) -> list:
        """The contact walls of the mesh (velocities of the moving_wall boundaries set):
        one :class:`MeshWall`, or its faces as DEM planes where the domain is a box
        (``fdfem.coupling.box_walls``: exact there, and the fused DEM path)."""
        from fdfem.coupling.box_walls import box_walls
        from fdfem.coupling.mesh_walls import MeshWall, set_boundary_velocities, wall_groups
        names = wall_groups(scene, mesh_data.groups) if scene.contact.enabled else []
        if not names:
            return []
        wall = MeshWall(mesh_data.mesh, mesh_data.facet_tags, [mesh_data.tag(n) for n in names],
                        "+".join(names), offset=0.5 * zone)
        set_boundary_velocities([wall], scene, mesh_data.groups)
        box = box_walls(mesh_data.mesh, wall)
        log.debug("contact walls %s: %s", wall.name,
                  f"{len(box.planes)} box planes" if box else "mesh facets")
        return [box if box is not None else wall]

    def walls_at_time(self, t: float) -> None:
        """The contact walls' velocities at t (a lid that changes speed; once per fluid
        step, at the middle of the DEM's interval)."""
        for wall in self.contact_walls:
            if wall.laws:
                wall.at_time(t)

    def _virtual_mass(self) -> np.ndarray:
        """Stabilise the explicit coupling of free bodies with a virtual mass (Schwarz,
        Kempe & Froehlich 2015, J. Comput. Phys. 281): M_v a is added to both sides of
        eq. (6), implicitly on the left and lagged on the right,

            (m + M_v) a^{n+1} = F_pen + (m - rho_f V) g + F_c + (M_v + rho_f V_f) a^n,

        F_pen the penalty part of eq. (7), rho_f V_f a^n the lagged inertia of the fluid of
        the forced cells (lambda > 0), which the forcing moves with the body.  Converged
        (a^{n+1} = a^n, e.g. at terminal velocity) this is eq. (6) with the full
        hydrodynamic force, whatever M_v.  The fluid answers a change of the body's
        velocity one step late with its added mass M_a (of the forced region as the mesh
        sees it); per step the error is multiplied by G = (M_v - M_a) / (m + M_v), stable
        iff M_a < m + 2 M_v (coupled scheme).  The projection scheme answers with the
        pressure of the step before, two steps late: (m + M_v) z^2 - M_v z + M_a = 0,
        stable iff M_a < m + M_v, a ~6-step oscillation at the limit.  M_a is a property of the body's envelope, not of its volume
        V: about rho_f pi R^2 for any 2D body inside a circle of radius R (a disk, a plate
        broadside, a 4-blade impeller, whose blades carry the fluid between them), and
        rho_f pi R^4 / 2 in rotation for a bladed one.  Hence

            M_v = C_v rho_f V_e,   I_v = C_v rho_f I_e   (C_v = ``immersed.virtual_mass``),

        V_e, I_e the volume and polar inertia of the ball of radius R_f about the body
        centre, R_f the farthest vertex of the forced cells at the initial pose (r + h for a
        disk; V_e -> V as h -> 0 for a round body).  With M_v = C_v rho_f V (the body's
        own volume) a thin impeller (V_e ~ 6 V, I_e ~ 13 I/rho_s) oscillated with a growing
        amplitude at C_v = 4 and 16 (docs/method.md).  The rigid bodies' mass and
        angular momentum are scaled by f = 1 + M_v / m and their inertia by
        f_I = 1 + I_v / I (I the smallest principal moment); the DEM then applies f m g as
        gravity, so the driver adds -(rho_f V + M_v) g.  Returns f per body (1 for fixed
        and prescribed bodies); sets ``inertia_factor`` (collective)."""
        from fdfem.dem.rigid import AXIS, FREE
        r = self.rigid
        cv = self.scene.immersed.virtual_mass
        factor = np.ones(r.n)
        self.inertia_factor = np.ones(r.n)
        self.accel = np.zeros((r.n, 3))
        self.angular_accel = np.zeros((r.n, 3))
        moving = (r.motion == FREE) | (r.motion == AXIS)
        if not moving.any():
            return factor
        ball_volume, ball_inertia = self._envelope()
        factor[moving] = 1.0 + cv * self.density * ball_volume[moving] / r.mass[moving]
        smallest = np.maximum(r.principal.min(axis=1), 1e-300)
        self.inertia_factor[moving] = 1.0 + cv * self.density * ball_inertia[moving] / smallest[moving]
        r.mass *= factor
        r.inv_mass = np.where(r.inv_mass > 0, r.inv_mass / factor, 0.0)
        r.principal *= self.inertia_factor[:, None]
        r.axis_inertia *= self.inertia_factor
        r.angmom *= self.inertia_factor[:, None]
        return factor

    def _envelope(self) -> tuple[np.ndarray, np.ndarray]:
        """Volume (N,) and polar moment per unit density (N,) of the ball about each
        body's centre through the farthest vertex of its forced cells (lambda > 0) at the
        current poses: the envelope whose added mass bounds the body's (collective)."""
        cells = self.colour.update([(s.shape, s.pose) for s in self.states()])
        reach = np.zeros(len(cells))
        for b, (c, centre) in enumerate(zip(cells, self.rigid.position)):
            ids = np.concatenate([c.internal_cells, c.interface_cells]).astype(np.int64)
            if len(ids):
                rel = self.colour.cell_vertices[ids] - centre[:self.dim]
                reach[b] = float(np.sqrt(np.einsum("cvi,cvi->cv", rel, rel).max()))
        total = np.zeros_like(reach)          # buffer reduction: pickled MAX fails on arrays of > 1 body
        self.colour.comm.Allreduce(reach, total, op=MPI.MAX)
        reach = np.maximum(total, self.radius)
        if self.dim == 2:
            volume = np.pi * reach ** 2
            return volume, 0.5 * volume * reach ** 2
        volume = 4.0 / 3.0 * np.pi * reach ** 3
        return volume, 0.4 * volume * reach ** 2

    def make_forcing(self, solver: Any) -> "ImmersedForcing":
        """The HFDIB forcing on the fluid solver's velocity space and step (passed to
        ``make_fluid_solver`` as a factory, so that u_ib and u share one numbering).
        The steady scheme has no dt: the penalty rate uses the flow time L/U."""
        from fdfem.ib.forcing import ImmersedForcing
        steady = self.scene.time.scheme == "steady"
        time_scale = self.scene.flow.length / self.scene.flow.velocity if steady else None
        bc = solver.boundaries
        self.forcing = ImmersedForcing(solver.V, self.colour, self.scene.immersed,
                                       None if steady else solver.dt, self.density,
                                       time_scale=time_scale, constrained_nodes=bc.constrained_nodes,
                                       slip_nodes=bc.slip_nodes,
                                       release_zone=self.collision_zone)
        if (self.scene.time.scheme == "projection" and self.scene.immersed.pressure_increment
                and self.responsive.any()):
            from fdfem.ib.pressure_increment import PressureForceChange
            self.pressure_force = PressureForceChange(self.forcing, solver.p, len(self.names))
        return self.forcing

    @staticmethod
    def _body_configs(scene) -> list[tuple[str, Any]]:
        """(name, BodyConfig) of every body, in the order of ``body_names`` (which
        ``build_bodies`` follows too)."""
        from fdfem.dem.population import body_names
        from fdfem.scene.schema import BodyConfig
        out = []
        pop = scene.bodies
        if pop.count:
            cfg = BodyConfig(shape=pop.shape, radius=pop.radius, density=pop.density, motion=pop.motion)
            out += [(name, cfg) for name in body_names(scene)[:pop.count]]
        out += list(scene.body.items())
        return out

    # -- state of the bodies as the forcing sees it -------------------------------------
    def states(self) -> list:
        """Pose and velocity of every body as the forcing sees it (``BodyState``); the
        same list again while the rigid state has not changed (a coupled step asks
        for it before and after the fluid step)."""
        from fdfem.ib.reconstruction import BodyState, BodyStates
        from fdfem.shapes.pose import Pose
        r = self.rigid
        key = b"".join(np.ascontiguousarray(a).tobytes()
                       for a in (r.position, r.quat, r.frame, r.velocity, r.omega))
        if self._states is not None and self._states[0] == key:
            return self._states[1]
        d = self.dim
        # one copy of each array, each body's rows of it (not a copy per body and array)
        position, velocity = r.position[:, :d].copy(), r.velocity[:, :d].copy()
        rotation = np.ascontiguousarray(r.shape_rotation()[:, :d, :d])
        omega = r.omega[:, 2].copy() if d == 2 else r.omega.copy()
        scalar_omega = omega.tolist() if d == 2 else omega
        out = BodyStates([BodyState(shape, Pose(position[b], rotation[b]), velocity[b],
                                    scalar_omega[b]) for b, shape in enumerate(self.shapes)],
                         position, rotation, velocity, omega)
        self._states = (key, out)
        return out

    # -- the coupling steps ---------------------------------------------------------------
    def before_fluid_step(self, u, dt: float = 0.0) -> None:
        """Colour function, cell lists and u_ib (collective) at the current poses, or, for
        kinematic bodies, at the poses and velocities of t + dt (moved here)."""
        if self.kinematic and self.dem is not None and dt > 0:
            self.dem.advance(dt)
            self.rigid.apply_prescribed(self.dem.time)
        t0 = time.perf_counter()
        states = self.states()
        if (self.moving and not self.fixed_colour) or not self._placed:
            self.cells = self.colour.update(states)
            self.all_cells = self.colour.all_cells
            self._placed = True
        t1 = time.perf_counter()
        self.forcing.update(states, u, self.cells)
        self.timings["colour"] += t1 - t0
        self.timings["reconstruction"] += time.perf_counter() - t1

    def solve_steady(self, solver) -> int:
        """Steady flow with the bodies at rest in their poses: u_ib depends on u (eqs 3-5),
        so Newton solves are repeated in a relaxed fixed point
        (``fdfem.ib.steady.solve_steady_immersed``); returns its iterations."""
        from fdfem.ib.steady import solve_steady_immersed
        t0 = time.perf_counter()
        states = self.states()
        self.cells = self.colour.update([(s.shape, s.pose) for s in states])
        self.all_cells = self.colour.all_cells
        self._placed = True
        self.timings["colour"] += time.perf_counter() - t0
        return solve_steady_immersed(solver, self.forcing, states)

    def after_fluid_step(self, u, dt: float) -> None:
        """Hydrodynamic forces (eq. 7), then the bodies over dt (DEM, eqs 6, 8, 9)."""
        t0 = time.perf_counter()
        # eq. (7): for free and axis bodies the penalty part only (the internal fluid's
        # inertia rho_f V a is lagged below); fixed and prescribed ones get d/dt rho_f int lambda u
        force, torque = self.forcing.hydrodynamic_force_arrays(
            u, self.states(), internal_inertia=~self.responsive)
        self.timings["forces"] += time.perf_counter() - t0
        if len(force):
            self.hydro_force[:, :self.dim] = force[:, :self.dim]
            if self.dim == 2:
                self.hydro_torque[:, 2] = torque[:, -1]
            else:
                self.hydro_torque[:] = torque[:, :3]
        if self.pressure_force is not None and dt > 0:
            self._add_pressure_increment()
        if self.dem is None or dt <= 0 or self.kinematic:
            return
        r = self.rigid
        extra = self.mass_factor - 1.0                         # M_v / m
        g = np.zeros(3)
        g[:min(3, len(self.scene.gravity))] = self.scene.gravity[:3]
        if self.dim == 2:
            g[2] = 0.0
        moving = extra > 0                     # C_v = 0: the plain explicit coupling
        m_true = r.mass / self.mass_factor
        rho_v = self.density * self.volumes
        # the forcing moves the fluid of all forced cells (internal + interface) with the
        # body: their volume, not V, is the internal mass that F_pen carries
        forced_volume, forced_inertia = self._forced_region()
        internal = np.where(moving, self.density * forced_volume / m_true, 0.0)
        lag = extra + internal                                     # (M_v + rho_f V_f) / m
        force = self.hydro_force + (lag * m_true)[:, None] * self.accel \
            - (self.responsive * rho_v + extra * m_true)[:, None] * g[None, :]   # buoyancy
        inertia = r.world_inertia() / self.inertia_factor[:, None, None]   # the true inertia
        rot_lag = (self.inertia_factor - 1.0)[:, None, None] * inertia + \
            (moving * self.density)[:, None, None] * forced_inertia
        torque = self.hydro_torque + np.einsum("bij,bj->bi", rot_lag, self.angular_accel)
        v0, w0 = r.velocity.copy(), r.omega.copy()
        self.dem.advance(dt, force, torque, damping=self._squeeze_rates())
        damping = self.dem.damping_impulse / dt       # the dashpot's mean force over the step
        self.accel, self.angular_accel = self._lagged_acceleration(v0, w0, force + damping,
                                                                   torque, g, dt)
        # report the whole hydrodynamic force: penalty part + rho_f V a of the internal fluid
        # (+ the squeeze dashpot's mean force, the lagged drag it stands for)
        self.hydro_force += (internal * m_true)[:, None] * self.accel + damping

    def _squeeze_rates(self) -> np.ndarray | None:
        """The rates of the squeeze dashpot of free disks at small gaps in 2D
        (``fdfem.coupling.squeeze``; ``immersed.squeeze_damping``), or None."""
        if not self.scene.immersed.squeeze_damping or self.dim != 2:
            return None
        from fdfem.coupling.squeeze import squeeze_rates
        from fdfem.dem.rigid import FREE
        r = self.rigid
        mu = self.density * self.scene.fluid.viscosity
        return squeeze_rates(r.position, self.radius, (r.motion == FREE) & r.round,
                             self.forcing.body_cell_size, mu, self.dem.walls,
                             0.5 * self.collision_zone)

    def _add_pressure_increment(self) -> None:
        """Free and pinned bodies also get the change of their pressure force over this
        projection step (``fdfem.ib.pressure_increment``): their pressure force then lags
        one step behind their velocity, not two.  Measured on a row of 8 disks settling in the
        still cavity (docs/method.md, "The two-step pressure lag"): without it the row's
        collective oscillation
        grows from 0.02 to 1 m/s within 150 steps (its drag c = 50 N s/m^2 per disk gives
        c dt / m = 1.8 > 1); with it the row settles at 6 mm/s.  Fixed and prescribed
        bodies keep the force of eq. (7) as it was (their motion does not answer it)."""
        force, torque = self.pressure_force(self.rigid.position)
        keep = self.responsive.astype(float)
        self.hydro_force[:, :self.dim] += keep[:, None] * force
        if self.dim == 2:
            self.hydro_torque[:, 2] += keep * torque[:, 0]
        else:
            self.hydro_torque += keep[:, None] * torque

    def _lagged_acceleration(self, v0: np.ndarray, w0: np.ndarray, force: np.ndarray,
                             torque: np.ndarray, g: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The accelerations the next step lags: (v^{n+1} - v^n) / dt, except for a body
        that touched something during the step, whose lag is zero.  The lag stands for
        the fluid's delayed answer -M_a a to a smooth acceleration; a contact changes the
        velocity within a fraction of the step (t_c << dt), and lagging that change puts
        (M_v - M_a) / (m + M_v) of it back into every following step: a disk that bounced
        off the floor at +1.3 m/s was pushed on to +3.8 and +6.2 m/s and bounced higher
        each time (tests/test_wall_impact.py).  Lagging only the contact-free part is no
        better: a body resting on the floor does not move, the fluid does not answer, and
        that lag grows step by step.  With a zero lag the scheme is (m + M_v) a^{n+1} =
        F^{n+1}: still stable (|G| = M_a / (m + M_v) < 1), only the transient of that
        step is heavier.  A contact is detected without the DEM's help: with constant
        loads over the step and no contact, the DEM's velocity change is exactly
        dt (F / m_s + g) (free bodies) or dt (a.T / I_a) a (pinned ones)."""
        from fdfem.dem.rigid import AXIS, FREE
        r = self.rigid
        accel = (r.velocity - v0) / dt
        alpha = (r.omega - w0) / dt
        free, pinned = r.motion == FREE, r.motion == AXIS
        expected = np.where(free[:, None], force / r.mass[:, None] + g[None, :], 0.0)
        if self.dim == 2:
            expected[:, 2] = 0.0
        a_axis = np.einsum("bi,bi->b", r.axis, torque) / r.axis_inertia
        expected_alpha = r.axis * a_axis[:, None]
        tol = 1e-8 * (np.linalg.norm(v0, axis=1) / dt + np.linalg.norm(expected, axis=1)) + 1e-12
        touched = free & (np.linalg.norm(accel - expected, axis=1) > tol)
        tol_w = 1e-8 * (np.linalg.norm(w0, axis=1) / dt + np.abs(a_axis)) + 1e-12
        touched |= pinned & (np.linalg.norm(alpha - expected_alpha, axis=1) > tol_w)
        self.touched = touched
        accel[touched] = 0.0
        alpha[touched] = 0.0
        return accel, alpha

    def _forced_region(self) -> tuple[np.ndarray, np.ndarray]:
        """Volume (N,) and inertia tensor (N, 3, 3) about the body centre of the forcing
        cells (lambda > 0) of each body, per unit density (collective): the cells' own
        volumes at their centroids, summed by body (one bincount per moment)."""
        from fdfem.ib.body_set import sum_by_body
        every = self.all_cells
        cells = np.concatenate([every.internal, every.interface]).astype(np.int64)
        body = np.concatenate([every.internal_owner, every.interface_owner]).astype(np.int64)
        mine = cells < self.colour.num_owned
        cells, body = cells[mine], body[mine]
        n = len(self.cells)
        vol = self.colour.volumes[cells]
        rel = self.colour.centroids[cells][:, :self.dim] - self.rigid.position[body, :self.dim]
        # sum vol, sum vol r_i r_j (i <= j) by body; I = sum vol (|r|^2 delta - r r^T)
        pairs = [(i, j) for i in range(self.dim) for j in range(i, self.dim)]
        local = sum_by_body(body, np.column_stack([vol] + [vol * rel[:, i] * rel[:, j]
                                                         for i, j in pairs]), n)
        total = np.zeros_like(local)
        self.colour.comm.Allreduce(local, total, op=MPI.SUM)
        second = np.zeros((n, 3, 3))
        for k, (i, j) in enumerate(pairs):
            second[:, i, j] = second[:, j, i] = total[:, 1 + k]
        inertia = np.trace(second, axis1=1, axis2=2)[:, None, None] * np.eye(3) - second
        return total[:, 0], inertia

    # -- checkpoint state (the Stateful protocol of fdfem.io.checkpoint) ------------------
    # name in the checkpoint -> attribute; per-body arrays, the same on every rank
    _STATE = {"accel": "accel", "angular_accel": "angular_accel",
              "hydro_force": "hydro_force", "hydro_torque": "hydro_torque",
              "volumes": "volumes", "responsive": "responsive", "mass_factor": "mass_factor",
              "peak_speed": "peak_speed"}

    def state(self) -> dict[str, np.ndarray]:
        """What a restart needs: the accelerations of the last step, which the
        virtual-mass coupling lags into the next one, and the last hydrodynamic force and
        torque (eq. (7), reported and recorded), and the peak speed so far (Re_max is a
        maximum over the whole run, not over the part after a restart).  ``volumes``, ``responsive`` and
        ``mass_factor`` follow from the scene; the checkpoint has always kept them and
        restoring them is a no-op for the same scene.  The rigid bodies, the DEM and the
        forcing are checkpointed as objects of their own.  In the projection scheme also
        the pressure force of the last step (``pressure_force``: the next step adds its
        change)."""
        out = {name: getattr(self, attr).copy() for name, attr in self._STATE.items()}
        if self.pressure_force is not None:
            out["pressure_force"] = self.pressure_force.last.copy()
        return out

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Copy the arrays of :meth:`state` into this object's (one row per body)."""
        for name, attr in self._STATE.items():
            current = getattr(self, attr)
            saved = np.asarray(state[name])
            if saved.shape != current.shape:
                raise ConfigError(f"checkpoint field '{name}' of the bodies has shape {saved.shape}, "
                                  f"this scene needs {current.shape} (another scene?)")
            current[...] = saved
        if self.pressure_force is not None and "pressure_force" in state:
            saved = np.asarray(state["pressure_force"])
            if saved.shape == self.pressure_force.last.shape:
                self.pressure_force.last[...] = saved

    def body_force(self, name: str) -> np.ndarray:
        """Hydrodynamic force on body ``name`` (for the flow monitor's coefficients)."""
        if name not in self.names:
            raise ConfigError(f"forces refer to body '{name}', which the scene does not have "
                              f"({', '.join(self.names)})")
        return self.hydro_force[self.names.index(name)]

    def record(self, t: float) -> dict[str, np.ndarray]:
        """Per-body state row at time t (for bodies.csv): position, angle/quaternion,
        velocities, hydrodynamic and contact force, torque."""
        r = self.rigid
        self.peak_speed = np.maximum(self.peak_speed, np.linalg.norm(r.velocity, axis=1))
        rows = {"t": np.full(r.n, t), "body": np.arange(r.n)}
        for k, ax in enumerate("xyz"[:self.dim]):
            rows[f"x_{ax}"] = r.position[:, k].copy()
        for k, ax in enumerate("xyz"[:self.dim]):
            rows[f"v_{ax}"] = r.velocity[:, k].copy()
        if self.dim == 2:
            rows["angle"] = r.angle()
            rows["omega_z"] = r.omega[:, 2].copy()
        else:
            q = r.shape_orientation()
            for k, c in enumerate("wxyz"):
                rows[f"q_{c}"] = q[:, k].copy()
            for k, ax in enumerate("xyz"):
                rows[f"omega_{ax}"] = r.omega[:, k].copy()
        contact = self.dem.cforce if self.dem is not None else np.zeros((r.n, 3))
        for k, ax in enumerate("xyz"[:self.dim]):
            rows[f"Fh_{ax}"] = self.hydro_force[:, k].copy()
        for k, ax in enumerate("xyz"[:self.dim]):
            rows[f"Fc_{ax}"] = np.asarray(contact)[:, k].copy()
        for k, ax in (enumerate("z") if self.dim == 2 else enumerate("xyz")):
            rows[f"Th_{ax}"] = self.hydro_torque[:, 2 if self.dim == 2 else k].copy()
        return rows

    def quantities(self, u) -> dict[str, float]:
        """Residual max |u - u_ib| of the forcing inside bodies and, for a single body,
        its final state (collective)."""
        out = {"ib_residual": float(self.forcing.residual(u))}
        if len(self.names) == 1:
            r = self.rigid
            for k, ax in enumerate("xyz"[:self.dim]):
                out[f"body_{ax}"] = float(r.position[0, k])
            for k, ax in enumerate("xyz"[:self.dim]):
                out[f"body_v{ax}"] = float(r.velocity[0, k])
            if self.dim == 2:
                out["body_omega_z"] = float(r.omega[0, 2])
            else:
                for k, ax in enumerate("xyz"):
                    out[f"body_omega_{ax}"] = float(r.omega[0, k])
            from fdfem.dem.rigid import FREE
            if self.rigid.motion[0] == FREE:          # a pinned body does not settle
                out.update(self.settling_quantities())
        return out

    def settling_quantities(self) -> dict[str, float]:
        """Of a single free body (the settling-disk benchmark, Glowinski et al. 2001):
        ``Re_max`` = max |v| d / nu over the recorded steps (d the diameter of the disk or
        sphere of the body's volume), ``v_terminal`` the final vertical velocity (v_y in
        2D, v_z in 3D; negative when settling), ``x_final`` the final x of its centre."""
        r = self.rigid
        volume = float(self.volumes[0])
        d = 2.0 * (np.sqrt(volume / np.pi) if self.dim == 2 else np.cbrt(3.0 * volume / (4.0 * np.pi)))
        nu = self.scene.fluid.viscosity
        return {"Re_max": float(self.peak_speed[0] * d / nu),
                "v_terminal": float(r.velocity[0, self.dim - 1]),
                "x_final": float(r.position[0, 0])}

    def wall_gaps(self, walls: "WallGaps") -> dict[str, np.ndarray]:
        """{``gap_<group>``: (N,) gap of each body to each wall group} (bodies.csv): a
        disk's or sphere's exactly, from its centre (``WallGaps.round_gaps``, one search
        of the centres), a shaped body's from its surface samples (``body_gaps``).  With
        50 disks the samples cost 10 of the 12 ms that the record took per step."""
        round_ = self.rigid.round
        if round_.all():
            return walls.round_gaps(self.rigid.position, self.radius)
        out = walls.body_gaps(self.surface_samples())
        if round_.any():
            for key, gap in walls.round_gaps(self.rigid.position[round_], self.radius[round_]).items():
                out[key][round_] = gap
        return out

    def surface_samples(self) -> list[np.ndarray]:
        """World coordinates (n, 3) of every body's surface samples (the shapes' own,
        also for disks and spheres): where the wall gaps of the contact quantities are
        measured."""
        states = self.states()
        local = [np.asarray(st.shape.surface_points, float)[:, :self.dim] for st in states]
        if not local:
            return []
        body = np.repeat(np.arange(len(states)), [len(x) for x in local])
        rot = np.array([st.pose.rotation for st in states])
        pos = np.array([st.pose.position for st in states])
        world = np.zeros((len(body), 3))
        world[:, :self.dim] = np.einsum("nj,nij->ni", np.vstack(local), rot[body]) + pos[body]
        return np.split(world, np.cumsum([len(x) for x in local])[:-1])

    def surfaces(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """World-coordinate surface of every body (for the ParaView file series)."""
        out = []
        for s, st in zip(self.shapes, self.states()):
            verts, cells = s.surface
            out.append((st.pose.to_world(np.asarray(verts)[:, :self.dim]), np.asarray(cells)))
        return out

