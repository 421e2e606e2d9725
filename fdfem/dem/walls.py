"""Walls of a DEM system: planes (a box), a cylinder, and the plane-wall contacts.

A wall is any object with ``distance(points) -> (d, normal)``: d > 0 inside the
domain, the unit normal pointing into it (fdfem.coupling.mesh_walls makes the walls
of a fluid mesh).  A wall may move tangentially (a driven lid): then it also has
``velocity(points) -> (n, 3)``, its velocity at the points, which the contact law
takes as the partner's velocity (eqs. 8-9 see v_body - v_wall; :func:`wall_velocity`).
A plane may slide in its own plane with a uniform velocity (``PlaneWall.velocity_of_plane``:
the lid of a box-shaped cavity).  Planes have a numba narrow phase of their own
(spheres/disks against planes, the fused DEM path); their broad phase is a near list of
the bodies whose surface was within the skin of the plane at the last rebuild.  Other walls go
through the point contacts of :mod:`fdfem.dem.narrow_phase`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numba
import numpy as np

from fdfem.dem.contact_law import apply_force, contact_force

__all__ = ["Wall", "PlaneWall", "CylinderWall", "box_walls", "near_planes", "plane_wall_forces",
           "wall_velocity"]


class Wall(Protocol):
    """A wall: distance of world points from it (> 0 on the domain side) and the unit
    normal pointing into the domain.  A moving wall adds ``velocity(points)``."""

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def wall_velocity(wall: Wall, points: np.ndarray) -> np.ndarray | None:
    """The wall's velocity (n, 3) at world points, or None for a wall at rest (no
    ``velocity`` method, or one that says it is at rest with ``moving = False``)."""
    velocity = getattr(wall, "velocity", None)
    if velocity is None or not getattr(wall, "moving", True):
        return None
    v = np.zeros((len(points), 3))
    w = np.asarray(velocity(points), float).reshape(len(points), -1)
    v[:, :w.shape[1]] = w[:, :3]
    return v


@dataclass
class PlaneWall:
    """The plane through ``point`` with unit ``normal`` pointing into the domain, sliding
    in its own plane with the uniform ``velocity_of_plane`` (3,) (zero: at rest)."""
    point: np.ndarray
    normal: np.ndarray
    name: str = "plane"
    velocity_of_plane: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.point = np.asarray(self.point, float)
        n = np.asarray(self.normal, float)
        self.normal = n / np.linalg.norm(n)
        self.set_velocity(np.zeros(3) if self.velocity_of_plane is None else self.velocity_of_plane)

    def set_velocity(self, velocity: np.ndarray) -> None:
        """Slide the plane with ``velocity`` (its normal part must vanish: a plane that
        moves along its normal would change the domain)."""
        v = np.zeros(3)
        w = np.asarray(velocity, float).ravel()[:3]
        v[:len(w)] = w
        if abs(v @ self.normal) > 1e-12 * max(float(np.linalg.norm(v)), 1e-300):
            raise ValueError(f"plane wall '{self.name}': velocity {v} is not in its plane")
        self.velocity_of_plane = v

    @property
    def moving(self) -> bool:
        return bool(np.any(self.velocity_of_plane != 0.0))

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.atleast_2d(points)
        return (p - self.point) @ self.normal, np.broadcast_to(self.normal, p.shape).copy()

    def velocity(self, points: np.ndarray) -> np.ndarray:
        """The plane's velocity (n, 3) at world points (the same everywhere)."""
        return np.broadcast_to(self.velocity_of_plane, (len(np.atleast_2d(points)), 3)).copy()


@dataclass
class CylinderWall:
    """The inside of a circular cylinder (axis through ``centre`` along ``axis``): a curved
    wall of a fluid domain (2D: a circle in the xy-plane with axis z)."""
    centre: np.ndarray
    axis: np.ndarray
    radius: float
    name: str = "cylinder"

    def __post_init__(self) -> None:
        self.centre = np.asarray(self.centre, float)
        a = np.asarray(self.axis, float)
        self.axis = a / np.linalg.norm(a)

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rel = np.atleast_2d(points) - self.centre
        radial = rel - np.outer(rel @ self.axis, self.axis)
        rho = np.linalg.norm(radial, axis=1)
        normal = -radial / np.where(rho > 0, rho, 1.0)[:, None]
        return self.radius - rho, normal


def box_walls(lower: Sequence[float], upper: Sequence[float], dim: int = 3) -> list[PlaneWall]:
    """The planes of the box [lower, upper] facing inwards (2D: the four sides)."""
    walls = []
    names = "xyz"
    lo, hi = np.zeros(3), np.zeros(3)
    lo[:min(3, len(lower))] = np.asarray(lower, float)[:3]
    hi[:min(3, len(upper))] = np.asarray(upper, float)[:3]
    for a in range(dim):
        n = np.zeros(3)
        n[a] = 1.0
        walls.append(PlaneWall(lo * n, n, f"{names[a]}_min"))
        walls.append(PlaneWall(hi * n, -n, f"{names[a]}_max"))
    return walls


# --- plane walls in numba (broad and narrow phase) ---------------------------------
@numba.njit(cache=True)
def near_planes(pos, radius, wall_p, wall_n, skin, near, first=0, stop=-1):
    """List of (body, plane) with the body's surface within ``skin`` of the plane (the
    approximate wall distance kept between rebuilds, as the paper's Verlet-list idea),
    bodies b in [first, stop) (stop < 0: all): near[k] = b * n_walls + w; returns the count."""
    nw = wall_p.shape[0]
    count = 0
    for b in range(first, pos.shape[0] if stop < 0 else stop):
        for w in range(nw):
            d = ((pos[b, 0] - wall_p[w, 0]) * wall_n[w, 0] + (pos[b, 1] - wall_p[w, 1]) * wall_n[w, 1]
                 + (pos[b, 2] - wall_p[w, 2]) * wall_n[w, 2])
            if d - radius[b] < skin:
                near[count] = b * nw + w
                count += 1
    return count


@numba.njit(cache=True)
def plane_wall_forces(wall_p, wall_n, wall_v, near, n_near, whist, pos, vel, omega, radius, mass,
                      inv_mass, is_round, force, torque, par, dt):
    """Sphere/disk - plane contacts of the near list; whist[b * n_walls + w] is the
    history of body b on wall w, wall_v[w] the plane's sliding velocity (eqs. 8-9 see
    v_body - v_wall at the contact point).  Returns the number of touching contacts."""
    touching = 0
    nw = wall_p.shape[0]
    for k in range(n_near):
        row = near[k]
        b = row // nw
        w = row - b * nw
        if not is_round[b] or inv_mass[b] == 0.0:
            continue
        n0, n1, n2 = wall_n[w, 0], wall_n[w, 1], wall_n[w, 2]
        d = (pos[b, 0] - wall_p[w, 0]) * n0 + (pos[b, 1] - wall_p[w, 1]) * n1 + (pos[b, 2] - wall_p[w, 2]) * n2
        delta = radius[b] - d
        if delta <= 0.0 and whist[row, 0] == 0.0 and whist[row, 1] == 0.0:
            continue
        dc = delta if delta > 0.0 else 0.0
        arm = radius[b] - 0.5 * dc
        r0, r1, r2 = -arm * n0, -arm * n1, -arm * n2
        w0, w1, w2 = omega[b, 0], omega[b, 1], omega[b, 2]
        vr0 = vel[b, 0] + w1 * r2 - w2 * r1 - wall_v[w, 0]
        vr1 = vel[b, 1] + w2 * r0 - w0 * r2 - wall_v[w, 1]
        vr2 = vel[b, 2] + w0 * r1 - w1 * r0 - wall_v[w, 2]
        f0, f1, f2, fn = contact_force(delta, n0, n1, n2, vr0, vr1, vr2, mass[b], radius[b],
                                       whist, row, par, dt)  # eqs. (8)-(9), m_eff = m
        apply_force(b, f0, f1, f2, r0, r1, r2, force, torque)
        if delta > 0.0:
            touching += 1
    return touching
