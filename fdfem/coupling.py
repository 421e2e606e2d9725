"""Bodies in a flow: the four-way coupling of HFDIB and DEM for one fluid mesh.

:class:`ImmersedBodies` holds, for the bodies of a scene, their body-frame shapes
(``fdfem.shapes``), their rigid-body state (``fdfem.bodies``), the colour function
(``fdfem.colour``), the forcing (``fdfem.fictitious``) and, when anything can move,
the DEM system (``fdfem.dem``) with the mesh's walls (``fdfem.walls``).

One fluid step of the explicit (staggered) coupling::

    before_fluid_step(u^n):  poses x^n -> lambda, cell lists (eq. 10) -> u_ib (eqs 3-5)
    fluid step with the forcing (eqs 1-2)                      -> u^{n+1}
    after_fluid_step(u^{n+1}): F_h, T_h (eq. 7) + buoyancy -> DEM sub-steps (eqs 6, 8, 9)

Only what a scene needs is built: fixed bodies get their colour function once and no
DEM; a single body with no walls to hit gets no contact search (``DemSystem`` decides);
a pinned body (``motion = "axis"``) integrates one rotation.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .config import ConfigError
from .log import get_logger

log = get_logger(__name__)

__all__ = ["ImmersedBodies"]


class ImmersedBodies:
    """The bodies of a fluid scene and everything that couples them to the flow."""

    def __init__(self, scene, mesh_data) -> None:
        from .colour import ColourField
        from .contact import ContactModel
        from .dem import DemSystem, build_bodies
        from .shapes import make_shape

        self.scene = scene
        self.dim = dim = mesh_data.dim
        self.density = scene.fluid.density
        base = Path(scene.source).parent if scene.source else None
        configs = self._body_configs(scene)
        sdf = scene.immersed.signed_distance_cells
        self.names = [n for n, _ in configs]
        self.shapes = [make_shape(cfg, dim, name, sdf_cells=sdf, base_dir=base) for name, cfg in configs]
        self.rigid = build_bodies(scene, dim, shapes=self.shapes)
        if self.rigid.names != self.names:
            raise RuntimeError("body order differs between shapes and rigid bodies")
        self.volumes = np.array([s.mass_properties(1.0)[0] for s in self.shapes])
        self.colour = ColourField(mesh_data.mesh, scene.immersed)
        self.forcing = None               # made by make_forcing on the solver's V
        from .bodies import FIXED
        self.moving = bool(np.any(self.rigid.motion != FIXED))
        self.dem = None
        if self.moving:
            from .walls import MeshWall, wall_groups
            names = wall_groups(scene, mesh_data.groups) if scene.contact.enabled else []
            walls = [MeshWall(mesh_data.mesh, mesh_data.facet_tags, [mesh_data.tag(n) for n in names],
                              "+".join(names))] if names else []
            self.dem = DemSystem(self.rigid, ContactModel.from_config(scene.contact), walls,
                                 scene.gravity)
        self.hydro_force = np.zeros((len(self.names), 3))
        self.hydro_torque = np.zeros((len(self.names), 3))
        self._placed = False
        self.cells = None

    def make_forcing(self, solver):
        """The HFDIB forcing on the fluid solver's velocity space and step (passed to
        ``make_fluid_solver`` as a factory, so that u_ib and u share one numbering).
        The steady scheme has no dt: the penalty rate uses the flow time L/U."""
        from .fictitious import ImmersedForcing
        steady = self.scene.time.scheme == "steady"
        time_scale = self.scene.flow.length / self.scene.flow.velocity if steady else None
        self.forcing = ImmersedForcing(solver.V, self.colour, self.scene.immersed,
                                       None if steady else solver.dt, self.density,
                                       time_scale=time_scale)
        return self.forcing

    @staticmethod
    def _body_configs(scene) -> list[tuple[str, Any]]:
        """(name, BodyConfig) of every body, in the order ``dem.build_bodies`` uses."""
        from .scene import BodyConfig
        out = []
        pop = scene.bodies
        if pop.count:
            width = len(str(pop.count - 1))
            cfg = BodyConfig(shape=pop.shape, radius=pop.radius, density=pop.density, motion=pop.motion)
            out += [(f"p{k:0{width}d}", cfg) for k in range(pop.count)]
        out += list(scene.body.items())
        return out

    # -- state of the bodies as the forcing sees it -------------------------------------
    def states(self) -> list:
        from .fictitious import BodyState
        from .shapes import Pose
        r = self.rigid
        rot = r.shape_rotation()
        out = []
        for b, shape in enumerate(self.shapes):
            if self.dim == 2:
                pose = Pose(r.position[b, :2].copy(), rot[b][:2, :2].copy())
                out.append(BodyState(shape, pose, r.velocity[b, :2].copy(), float(r.omega[b, 2])))
            else:
                pose = Pose(r.position[b].copy(), rot[b].copy())
                out.append(BodyState(shape, pose, r.velocity[b].copy(), r.omega[b].copy()))
        return out

    # -- the coupling steps ---------------------------------------------------------------
    def before_fluid_step(self, u) -> None:
        """Colour function, cell lists and u_ib at the current poses (collective)."""
        states = self.states()
        if self.moving or not self._placed:
            self.cells = self.colour.update([(s.shape, s.pose) for s in states])
            self._placed = True
        self.forcing.update(states, u, self.cells)

    def after_fluid_step(self, u, dt: float) -> None:
        """Hydrodynamic forces (eq. 7), then the bodies over dt (DEM, eqs 6, 8, 9)."""
        forces = self.forcing.hydrodynamic_forces(u, self.states())
        for b, (f, t) in enumerate(forces):
            self.hydro_force[b, :self.dim] = np.asarray(f)[:self.dim]
            t = np.atleast_1d(np.asarray(t, float))
            if self.dim == 2:
                self.hydro_torque[b, 2] = t[-1]
            else:
                self.hydro_torque[b] = t[:3]
        if self.dem is None:
            return
        # buoyancy: the kinematic pressure carries no hydrostatic part, so add -rho_f V g
        g = np.zeros(3)
        g[:min(3, len(self.scene.gravity))] = self.scene.gravity[:3]
        buoyancy = -self.density * self.volumes[:, None] * g[None, :]
        if self.dim == 2:
            buoyancy[:, 2] = 0.0
        self.dem.advance(dt, self.hydro_force + buoyancy, self.hydro_torque)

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
        return out

    def surfaces(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """World-coordinate surface of every body (for the ParaView file series)."""
        out = []
        for s, st in zip(self.shapes, self.states()):
            verts, cells = s.surface
            out.append((st.pose.to_world(np.asarray(verts)[:, :self.dim]), np.asarray(cells)))
        return out

