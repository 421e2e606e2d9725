"""Walls of the fluid mesh as contact partners for the DEM.

The DEM (``fdfem.dem``, no dolfinx) needs, for points near a body, the distance to
the domain's wall-type boundary and the normal pointing into the fluid.  This module
extracts the wall facets from the distributed mesh once, gathers them on every rank
(a boundary has few facets compared with the volume), and answers distance queries
exactly against the facet polygons: plane or curved, any shape the mesh has.

A ``moving_wall`` boundary (a driven lid) gives its facets its velocity
(:func:`set_boundary_velocities`): the DEM contact then sees the wall's own velocity
(eqs. 8-9 with v_body - v_wall), so a body touching the lid is dragged and spun up
in the lid's direction.  :class:`WallGaps` measures, per wall group, the gap of a
body's surface to it (for the contact quantities of docs/method.md).
"""
from __future__ import annotations

import numpy as np
from mpi4py import MPI
from scipy.spatial import cKDTree

from fdfem import compat
from fdfem.shapes.surface import closest_point_on_triangles

__all__ = ["MeshWall", "wall_groups", "set_boundary_velocities", "WallGaps"]


def wall_groups(scene, groups: dict[str, int]) -> list[str]:
    """Names of the boundary groups bodies collide with: ``contact.walls``, or every
    boundary of type wall / moving_wall / slip."""
    if scene.contact.walls:
        for name in scene.contact.walls:
            if name not in groups:
                from fdfem.scene.config import ConfigError
                raise ConfigError(f"contact.walls names '{name}', which is not a physical group "
                                  f"of the mesh ({', '.join(sorted(groups))})")
        return list(scene.contact.walls)
    return [n for n, bc in scene.boundaries.items()
            if bc.type in ("wall", "moving_wall", "slip") and n in groups]


class MeshWall:
    """The union of the mesh facets tagged with ``tags``, as a :class:`fdfem.dem.walls.Wall`.

    ``distance(points)`` returns the distance to the closest facet (positive on the fluid
    side) and the unit normal pointing into the fluid, computed from the closest point
    (so edges and corners are handled).  ``velocity(points)`` is the velocity of the
    closest facet (zero until :meth:`set_velocity` gives a group one; ``moving`` says
    whether any facet moves).  ``offset`` moves the wall into the fluid for the DEM (the
    collision zone, ``fdfem.dem.population.collision_zone``): the distance returned is
    the facet's minus ``offset``."""

    def __init__(self, mesh, facet_tags, tags: list[int], name: str = "walls",
                 offset: float = 0.0) -> None:
        self.name = name
        self.offset = float(offset)
        self.laws: list = []            # (tag, expression of t) of the moving facets
        comm: MPI.Comm = mesh.comm
        facets = np.concatenate([compat.facet_tag_lookup(facet_tags, t) for t in tags]) \
            if tags else np.zeros(0, np.int32)
        nowned = mesh.topology.index_map(mesh.topology.dim - 1).size_local
        facet_tag = np.concatenate([np.full(len(compat.facet_tag_lookup(facet_tags, t)), t, np.int32)
                                    for t in tags]) if tags else np.zeros(0, np.int32)
        facet_tag = facet_tag[facets < nowned]
        facets = facets[facets < nowned]
        gdim = mesh.geometry.dim
        verts = compat.facet_vertex_coordinates(mesh, facets)[:, :, :gdim]
        cells = compat.boundary_facet_cell(mesh, facets)
        inner = compat.cell_vertex_coordinates(mesh)[cells].mean(axis=1)[:, :gdim]
        verts = np.concatenate(comm.allgather(verts)) if comm.size > 1 else verts
        inner = np.concatenate(comm.allgather(inner)) if comm.size > 1 else inner
        facet_tag = np.concatenate(comm.allgather(facet_tag)) if comm.size > 1 else facet_tag
        self.dim = gdim
        self.facet_tag = facet_tag                      # physical group of each facet
        self.facet_velocity = np.zeros((len(verts), 3))
        self.moving = False
        self.vertices = verts                          # (n, gdim, gdim)
        centroid = verts.mean(axis=1)
        self.normals = self._inward_normals(verts, inner - centroid)
        self.size = float(np.max(np.linalg.norm(verts - centroid[:, None], axis=2))) if len(verts) else 0.0
        self.tree = cKDTree(centroid) if len(verts) else None

    @staticmethod
    def _inward_normals(verts: np.ndarray, towards: np.ndarray) -> np.ndarray:
        if verts.shape[1] == 2:   # segments in 2D
            t = verts[:, 1] - verts[:, 0]
            n = np.column_stack([-t[:, 1], t[:, 0]])
        else:                      # triangles in 3D
            n = np.cross(verts[:, 1] - verts[:, 0], verts[:, 2] - verts[:, 0])
        n /= np.linalg.norm(n, axis=1)[:, None]
        flip = np.einsum("ij,ij->i", n, towards) < 0
        n[flip] *= -1
        return n

    def set_velocity(self, tag: int, velocity: np.ndarray) -> None:
        """Give the facets of group ``tag`` a velocity: (3,), or (n_facets_of_tag, 3)
        (e.g. an expression of x evaluated at their centroids)."""
        sel = self.facet_tag == tag
        self.facet_velocity[sel] = velocity
        self.moving = bool(np.any(self.facet_velocity != 0.0))

    def set_velocity_law(self, tag: int, expr, t: float) -> None:
        """The velocity of group ``tag``: the vector expression ``expr`` at its facet
        centroids at time t."""
        centroids = self.facet_centroids(tag)
        v = np.zeros((len(centroids), 3))
        if len(centroids):
            expr.t = t
            v[:, :self.dim] = expr(np.asarray(centroids, float).T).T
        self.set_velocity(tag, v)

    def at_time(self, t: float) -> None:
        """Re-evaluate the time-dependent wall velocities at t (the driver calls it once
        per fluid step, at the middle of the DEM's interval)."""
        for tag, expr in self.laws:
            self.set_velocity_law(tag, expr, t)

    def facet_centroids(self, tag: int) -> np.ndarray:
        """Centroids (n, gdim) of the facets of group ``tag``, in facet order."""
        return self.vertices[self.facet_tag == tag].mean(axis=1)

    def velocity(self, points: np.ndarray) -> np.ndarray:
        """Velocity (n, 3) of the wall at world points: that of the closest facet."""
        p = np.atleast_2d(np.asarray(points, float))
        if self.tree is None or not self.moving:
            return np.zeros((len(p), 3))
        return self.facet_velocity[self._closest(p)[2]]

    def distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d, normal, _ = self.distance_and_velocity(points)
        return d, normal

    def distance_and_velocity(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``distance(points)`` and the velocity (n, 3) of the same closest facets (None
        at rest), from one closest-facet search: the DEM's contact with a disk or sphere
        needs both at every sub-step, and the contact point lies on the normal through
        the centre, so its closest facet is the centre's."""
        p = np.atleast_2d(np.asarray(points, float))
        if self.tree is None:
            return np.full(len(p), np.inf), np.zeros_like(p), None
        best_d, normal, facet = self._closest(p)
        velocity = self.facet_velocity[facet] if self.moving else None
        return best_d - self.offset, normal, velocity

    def _closest(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance, inward normal (n, 3) and closest facet of points p (n, >= gdim)."""
        pts = p[:, :self.dim]
        n, k = len(pts), min(8, len(self.vertices))
        _, cand = self.tree.query(pts, k=k)
        cand = cand.reshape(n, k)
        # the k candidate facets of every point at once; the first nearest wins (as in a
        # loop over the candidates that keeps a strictly nearer one)
        rep = np.repeat(pts, k, axis=0)
        c = _closest_on_simplex(rep, self.vertices[cand.ravel()])
        d = np.linalg.norm(rep - c, axis=1).reshape(n, k)
        j = np.argmin(d, axis=1)              # k >= 1: a wall with a tree has facets
        rows = np.arange(n)
        best_d, best_c, best_f = d[rows, j], c.reshape(n, k, -1)[rows, j], cand[rows, j]
        diff = pts - best_c
        side = np.einsum("ij,ij->i", diff, self.normals[best_f])
        sign = np.where(side < 0, -1.0, 1.0)
        normal = np.where(best_d[:, None] > 1e-14 * max(self.size, 1e-300),
                          diff / np.maximum(best_d, 1e-300)[:, None] * sign[:, None],
                          self.normals[best_f])
        out = np.zeros_like(p)
        out[:, :self.dim] = normal
        return sign * best_d, out, best_f


def set_boundary_velocities(walls: list, scene, groups: dict[str, int]) -> None:
    """Give the facets of every ``moving_wall`` boundary of ``scene`` in the mesh walls
    ``walls`` the boundary's velocity (expressions of x, y, z evaluated at the facet
    centroids, at t = 0; one that depends on t is kept and re-evaluated by
    :meth:`MeshWall.at_time`, so that a lid that stops stops for the contact too)."""
    from fdfem.scene.expressions import vector_expression
    for name, bc in scene.boundaries.items():
        if bc.type != "moving_wall" or name not in groups:
            continue
        for wall in walls:
            if not isinstance(wall, MeshWall) or not np.any(wall.facet_tag == groups[name]):
                continue
            expr = vector_expression(bc.velocity, wall.dim, f"boundaries.{name}.velocity")
            if expr.depends_on_time:
                wall.laws.append((groups[name], expr))
            wall.set_velocity_law(groups[name], expr, 0.0)


class WallGaps:
    """Gap of each body's surface samples to each wall group (for the contact
    quantities): ``gaps(surface_points) -> {"gap_<group>": min signed distance}``,
    negative when the surface is behind the wall (an overlap).  Collective to build."""

    def __init__(self, mesh, facet_tags, groups: dict[str, int], names: list[str]) -> None:
        from fdfem.coupling.box_walls import box_walls
        self.walls = {name: MeshWall(mesh, facet_tags, [groups[name]], name) for name in names}
        # a group made of whole faces of a box domain: its planes (exact, and no search)
        self.planes = {name: box.planes for name, wall in self.walls.items()
                       if (box := box_walls(mesh, wall)) is not None}
        self._grid: _DistanceGrid | None = None     # built at the first pruned body_gaps

    def gaps(self, surface_points: np.ndarray) -> dict[str, float]:
        """{``gap_<group>``: smallest distance of the world points to that group}."""
        return {f"gap_{name}": float(wall.distance(surface_points)[0].min())
                for name, wall in self.walls.items()}

    def round_gaps(self, centres: np.ndarray, radius: np.ndarray) -> dict[str, np.ndarray]:
        """{``gap_<group>``: (N,) gap of each disk or sphere}: the distance of its centre
        less its radius, exact for any wall shape (the distance of a ball to a set is that
        of its centre less its radius; an overlap gives minus the depth of the centre's
        closest point), from one closest-facet search of the N centres."""
        centres = np.atleast_2d(np.asarray(centres, float))
        return {f"gap_{name}": self._centre_distance(name, centres) - np.asarray(radius, float)
                for name in self.walls}

    def _centre_distance(self, name: str, centres: np.ndarray) -> np.ndarray:
        """Distance of points to wall group ``name``: the nearest of its box planes
        (inside a box the same as the facets'), or the closest-facet search."""
        planes = self.planes.get(name)
        if planes is None:
            return self.walls[name].distance(centres)[0]
        return np.min([p.distance(centres)[0] for p in planes], axis=0)

    def body_gaps(self, samples: list[np.ndarray]) -> dict[str, np.ndarray]:
        """{``gap_<group>``: (N,) gap of each body}, ``samples`` the world surface points
        of the N bodies: ``gaps`` of every body, the same values with less work.  Many
        bodies (more than PRUNE_POINTS samples in all): a body whose samples lie on the
        fluid side of every facet of a group (a convex domain, the body inside) has a
        gap >= 0 there, the smallest ``MeshWall.distance`` of its samples; only the
        samples whose lower bound of the distance (``_DistanceGrid``) does not exceed
        the distance of the body's most promising sample are evaluated.  The others
        (and few bodies) evaluate every sample."""
        if not samples:
            return {f"gap_{name}": np.zeros(0) for name in self.walls}
        points = np.vstack(samples)
        counts = np.array([len(x) for x in samples])
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        walls = {name: w for name, w in self.walls.items() if w.tree is not None}
        out = {f"gap_{name}": np.minimum.reduceat(wall.distance(points)[0], starts)
               for name, wall in self.walls.items()
               if len(points) <= PRUNE_POINTS or name not in walls}
        if len(out) == len(self.walls):
            return out
        if self._grid is None:
            self._grid = _DistanceGrid(list(walls.values()))
        body = np.repeat(np.arange(len(counts)), counts)
        pts = points[:, :self._grid.dim]
        node, slack = self._grid.locate(pts)
        # the box of each body's samples, for the fluid-side certificate
        lo, hi = np.minimum.reduceat(pts, starts), np.maximum.reduceat(pts, starts)
        for name, wall in walls.items():
            if f"gap_{name}" in out:
                continue
            lower = self._grid.values[wall.name][node] - slack
            out[f"gap_{name}"] = self._pruned_gaps(wall, lower, points, body, starts, lo, hi)
        return out

    @staticmethod
    def _pruned_gaps(wall: MeshWall, lower: np.ndarray, points: np.ndarray, body: np.ndarray,
                     starts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Per body, min of ``wall.distance`` over its samples (see ``body_gaps``):
        ``lower`` a lower bound of each sample's distance, ``lo``, ``hi`` the boxes of
        the bodies' samples."""
        centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        side = (centre @ wall.normals.T - np.einsum("fi,fi->f", wall.vertices[:, 0], wall.normals)
                - half @ np.abs(wall.normals).T)
        least = np.minimum.reduceat(lower, starts)
        certified = np.all(side >= 0.0, axis=1) & np.isfinite(least)
        # the most promising sample of each body: its (first) smallest lower bound
        ties = np.flatnonzero(lower == least[body])
        best = ties[np.unique(body[ties], return_index=True)[1]]
        upper = wall.distance(points[best])[0]
        evaluate = ~certified[body] | (lower <= upper[body])
        evaluate[best] = False
        gaps = upper.copy()
        idx = np.flatnonzero(evaluate)
        if len(idx):
            np.minimum.at(gaps, body[idx], wall.distance(points[idx])[0])
        return gaps


PRUNE_POINTS = 4096      # more surface samples than this: body_gaps prunes by a lower bound
_GRID_NODES = {2: 1 << 16, 3: 1 << 17}   # nodes of the distance grid of _DistanceGrid
_GRID_FACETS = 8                          # facets of nearest centroid evaluated per node


class _DistanceGrid:
    """Lower bounds of the distance of points to the facets of walls: the exact distance
    at the nodes of a uniform grid over the walls' box, minus the distance of the point
    to its nearest node (a distance is 1-Lipschitz); -inf outside the grid."""

    def __init__(self, walls: list[MeshWall]) -> None:
        d = self.dim = walls[0].dim
        verts = np.vstack([w.vertices.reshape(-1, d) for w in walls])
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        ext = np.maximum(hi - lo, 1e-12 * max(float(np.max(hi - lo)), 1e-300))
        per = np.maximum(2, np.round(ext / (np.prod(ext) / _GRID_NODES[d]) ** (1.0 / d))).astype(int)
        self.lo, self.shape, self.spacing = lo, per, ext / (per - 1)
        axes = [lo[k] + self.spacing[k] * np.arange(per[k]) for k in range(d)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, d)
        self.values = {w.name: np.append(self._node_distance(w, nodes), -np.inf) for w in walls}

    @staticmethod
    def _node_distance(wall: MeshWall, nodes: np.ndarray) -> np.ndarray:
        """Distance (a lower bound, exact in practice) of nodes to the wall's facets:
        exact to the k facets of nearest centroid; any other facet is at least (distance
        of the (k+1)-th centroid - facet size) away."""
        k = min(_GRID_FACETS, len(wall.vertices))
        more = k < len(wall.vertices)
        far, cand = wall.tree.query(nodes, k=k + 1 if more else k)
        far, cand = far.reshape(len(nodes), -1), cand.reshape(len(nodes), -1)
        dist = far[:, k] - wall.size if more else np.full(len(nodes), np.inf)
        for j in range(k):
            c = _closest_on_simplex(nodes, wall.vertices[cand[:, j]])
            np.minimum(dist, np.linalg.norm(nodes - c, axis=1), out=dist)
        return dist

    def locate(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat index of each point's nearest node (the -inf entry outside the grid) and
        the distance to it plus a margin for the rounding of the node distances."""
        ijk = np.rint((pts - self.lo) / self.spacing).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < self.shape), axis=1)
        ijk = np.clip(ijk, 0, self.shape - 1)
        slack = np.linalg.norm(pts - (self.lo + ijk * self.spacing), axis=1) \
            + 1e-9 * float(np.max(self.spacing))
        flat = np.ravel_multi_index(tuple(ijk.T), tuple(self.shape))
        return np.where(inside, flat, int(np.prod(self.shape))), slack


def _closest_on_simplex(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Closest points on segments (v: (n, 2, d)) or triangles (v: (n, 3, 3)) to p (n, d)."""
    if v.shape[1] == 2:
        a, b = v[:, 0], v[:, 1]
        ab = b - a
        t = np.minimum(np.maximum(np.einsum("ij,ij->i", p - a, ab) / np.einsum("ij,ij->i", ab, ab),
                                  0.0), 1.0)                  # np.clip, without its overhead
        return a + t[:, None] * ab
    return closest_point_on_triangles(p, v[:, 0], v[:, 1], v[:, 2])
