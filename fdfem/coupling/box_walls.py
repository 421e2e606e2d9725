"""The walls of a box-shaped fluid domain as DEM planes.

Most scenes with contact live in a box: the cavity, a channel's walls, the ten Cate
tank.  For a point inside a box the distance to its boundary is the smallest distance to
the planes of its faces, so every face that is wholly a contact wall can be an infinite
:class:`fdfem.dem.walls.PlaneWall` with no loss of exactness, and a body in a corner gets
one contact per face (the closest-facet search of :class:`MeshWall` gives one per wall
group).  Planes of round bodies go through the fused numba sub-cycle of the DEM (one call
per fluid step) instead of a Python sub-step with a facet search (measured on the 50-disk
cavity, bench/bench_coupled.py: docs/method.md, "Box walls").

:func:`box_walls` decides: the domain must be the box of its boundary (every exterior
facet on a face of the bounding box), each face must be all contact wall or none of it,
and a moving face must slide in its plane with one velocity (a lid whose speed depends
on t, not on x).  Otherwise the mesh wall stays as it is.
"""
from __future__ import annotations

import numpy as np

from fdfem import compat
from fdfem.coupling.mesh_walls import MeshWall
from fdfem.dem.walls import PlaneWall

__all__ = ["BoxWalls", "box_walls"]

_AXES = "xyz"


class BoxWalls:
    """The contact faces of a box domain as planes (``planes``, the DEM's walls), their
    velocities taken from the :class:`MeshWall` they replace: :meth:`at_time` re-evaluates
    its time-dependent laws (a lid that stops) and slides the planes with them."""

    planes: list[PlaneWall]
    source: MeshWall

    def __init__(self, source: MeshWall, planes: list[PlaneWall], facets: list[np.ndarray]) -> None:
        self.source = source
        self.planes = planes
        self._facets = facets            # the source's facets on each plane's face
        self.name = source.name
        self._slide()

    @property
    def laws(self) -> list:
        return self.source.laws

    def at_time(self, t: float) -> None:
        """The faces' velocities at time t (the driver calls it once per fluid step)."""
        self.source.at_time(t)
        self._slide()

    def _slide(self) -> None:
        for plane, facets in zip(self.planes, self._facets):
            plane.set_velocity(self.source.facet_velocity[facets].mean(axis=0))


def box_walls(mesh, wall: MeshWall) -> BoxWalls | None:
    """``wall`` (its velocities set) as the planes of the domain's box, or None where
    that would not be exact (see the module docstring).  Collective."""
    if wall.tree is None:
        return None
    gdim = wall.dim
    exterior = _exterior_facet_vertices(mesh, gdim)
    lo, hi = exterior.reshape(-1, gdim).min(axis=0), exterior.reshape(-1, gdim).max(axis=0)
    tol = 1e-9 * float(np.max(hi - lo))
    face_of_exterior = _faces(exterior, lo, hi, tol)
    face_of_wall = _faces(wall.vertices, lo, hi, tol)
    if np.any(face_of_exterior < 0) or np.any(face_of_wall < 0):
        return None                      # not a box, or a wall facet inside the domain
    measure_exterior = np.bincount(face_of_exterior, _measure(exterior), 2 * gdim)
    measure_wall = np.bincount(face_of_wall, _measure(wall.vertices), 2 * gdim)
    faces = np.flatnonzero(measure_wall > 0)
    if np.any(np.abs(measure_wall[faces] - measure_exterior[faces]) > 1e-9 * measure_exterior[faces]):
        return None                      # a face partly wall, partly something else
    moving_tags = {tag for tag, expr in wall.laws if expr.depends_on_space}
    planes, facets = [], []
    for face in faces:
        axis, side = divmod(int(face), 2)
        mine = np.flatnonzero(face_of_wall == face)
        if moving_tags & set(wall.facet_tag[mine].tolist()):
            return None                  # a velocity law that varies along the face
        v = wall.facet_velocity[mine]
        if np.any(np.abs(v - v.mean(axis=0)) > 1e-12 * max(float(np.abs(v).max()), 1e-300)):
            return None
        normal = np.zeros(3)
        normal[axis] = 1.0 if side == 0 else -1.0
        point = np.zeros(3)
        point[axis] = (lo if side == 0 else hi)[axis]
        point += wall.offset * normal    # the collision zone moves the wall into the fluid
        plane = PlaneWall(point, normal, f"{wall.name}:{_AXES[axis]}_{'min' if side == 0 else 'max'}")
        try:
            plane.set_velocity(v.mean(axis=0))
        except ValueError:
            return None                  # a face that moves along its normal
        planes.append(plane)
        facets.append(mine)
    return BoxWalls(wall, planes, facets)


def _exterior_facet_vertices(mesh, gdim: int) -> np.ndarray:
    """Vertices (n, gdim, gdim) of every exterior facet of the mesh, on every rank."""
    facets = compat.exterior_facets(mesh)
    facets = facets[facets < mesh.topology.index_map(mesh.topology.dim - 1).size_local]
    verts = compat.facet_vertex_coordinates(mesh, facets)[:, :, :gdim]
    return np.concatenate(mesh.comm.allgather(verts)) if mesh.comm.size > 1 else verts


def _faces(verts: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    """The box face (2 axis + 0 for the lower, + 1 for the upper side) each facet lies
    on, -1 for none."""
    out = np.full(len(verts), -1, np.int64)
    for axis in range(verts.shape[2]):
        for side, level in enumerate((lo[axis], hi[axis])):
            on = np.all(np.abs(verts[:, :, axis] - level) <= tol, axis=1)
            out[on & (out < 0)] = 2 * axis + side
    return out


def _measure(verts: np.ndarray) -> np.ndarray:
    """Length (2D) or area (3D) of each facet."""
    if verts.shape[1] == 2:
        return np.linalg.norm(verts[:, 1] - verts[:, 0], axis=1)
    return 0.5 * np.linalg.norm(np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0]), axis=1)
