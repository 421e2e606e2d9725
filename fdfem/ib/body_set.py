"""All immersed bodies of one update at once: poses as arrays, shapes in geometry groups.

The colour function and the forcing evaluate the shapes' signed distance, inside test
and normal on points that belong to many bodies.  Calling a shape once per body costs
Python time in proportion to the number of bodies (25 % of a fluid step with 100 disks,
issue 8); bodies of one population share their geometry, so the points of all bodies
of a geometry group are mapped to their own body frames in one array operation and
passed to one shape call.  Two shapes are in one group when they are of the same class
and every attribute but the name is equal (arrays element by element); anything else
keeps a group of its own.  A disk's or a sphere's queries do not depend on its
rotation, so their points are only translated into the body frame (the map x - c, not
R^T (x - c)): the same answers up to round-off, without the per-point rotation, which
cost about 1 ms per step with 50 disks.  No dolfinx.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from fdfem.ib.reconstruction import BodyStates
from fdfem.shapes.analytic import Disk, Sphere
from fdfem.shapes.base import Shape

__all__ = ["BodySet", "ShapeGroups", "ranges", "sum_by_body"]


def _same_value(a: Any, b: Any) -> bool:
    if a is b:
        return True
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
                and a.dtype == b.dtype and bool(np.array_equal(a, b)))
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same_value, a, b))
    if isinstance(a, (int, float, str, bool, type(None))) and type(a) is type(b):
        return a == b
    return False                     # other objects: only the same object is the same


def same_geometry(a: Shape, b: Shape) -> bool:
    """Whether two shapes answer every geometric query alike (same class, same
    attributes but the name)."""
    if a is b:
        return True
    if type(a) is not type(b):
        return False
    da, db = vars(a), vars(b)
    keys = (da.keys() | db.keys()) - {"name"}
    return all(k in da and k in db and _same_value(da[k], db[k]) for k in keys)


class ShapeGroups:
    """Bodies grouped by geometry, computed once per list of shape objects (the shapes
    are held, so that the ids of the key stay theirs)."""

    def __init__(self) -> None:
        self._key: tuple[int, ...] | None = None
        self._shapes: list[Shape] = []
        self.groups: list[tuple[Shape, np.ndarray]] = []
        self.group_of: np.ndarray = np.zeros(0, np.int64)
        self.corners: np.ndarray = np.zeros((0, 1, 1))      # (N, 2^dim, dim) box corners
        self.round: np.ndarray = np.zeros(0, bool)           # queries independent of rotation
        self._attributes: dict[str, np.ndarray] = {}

    def of(self, shapes: Sequence[Shape]) -> "ShapeGroups":
        key = tuple(map(id, shapes))
        if key != self._key:
            reps: list[Shape] = []
            group_of = np.empty(len(shapes), np.int64)
            for b, s in enumerate(shapes):
                g = next((k for k, r in enumerate(reps) if same_geometry(r, s)), len(reps))
                if g == len(reps):
                    reps.append(s)
                group_of[b] = g
            self.groups = [(r, np.flatnonzero(group_of == g)) for g, r in enumerate(reps)]
            self.group_of = group_of
            self._key, self._shapes = key, list(shapes)
            self._attributes = {}
            self.corners = np.array([_corners(s) for s in shapes]) if shapes else np.zeros((0, 1, 1))
            self.round = np.array([type(s) in (Disk, Sphere) for s in shapes], bool)
        return self

    def attribute(self, name: str) -> np.ndarray:
        """A scalar attribute of every shape, (N,) (e.g. ``bounding_radius``)."""
        if name not in self._attributes:
            self._attributes[name] = np.array([float(getattr(s, name)) for s in self._shapes])
        return self._attributes[name]


def _corners(shape: Shape) -> np.ndarray:
    """The 2^dim corners of a shape's body-frame bounding box (``Pose.world_aabb``)."""
    lo, hi = shape.aabb
    d = len(lo)
    return np.array(np.meshgrid(*[[lo[k], hi[k]] for k in range(d)],
                                indexing="ij")).reshape(d, -1).T


def ranges(starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """Concatenation of arange(starts[i], stops[i]) over i (int64)."""
    starts = np.asarray(starts, np.int64)
    lengths = np.maximum(np.asarray(stops, np.int64) - starts, 0)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(lengths)[:-1]]), lengths)
    return np.arange(total, dtype=np.int64) + offsets


def sum_by_body(body: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Column sums (n, k) of the rows ``values`` (m, k) of each body ``body`` (m,), in
    row order; float also when this rank has no rows (``np.bincount`` of nothing is
    int64, which an Allreduce into floats would misread)."""
    out = np.zeros((n, values.shape[1]))
    for j in range(values.shape[1]):
        out[:, j] = np.bincount(body, weights=values[:, j], minlength=n)
    return out


class BodySet:
    """Poses of N bodies as arrays and their shapes in geometry groups: shape queries on
    world points, each point with the index of its body."""

    def __init__(self, shapes: Sequence[Shape], positions: np.ndarray, rotations: np.ndarray,
                 groups: ShapeGroups) -> None:
        self.shapes = list(shapes)
        self.n = len(self.shapes)
        self.position = np.asarray(positions, float)          # (N, dim)
        self.rotation = np.asarray(rotations, float)          # (N, dim, dim) body -> world
        self.dim = self.position.shape[1] if self.n else 0
        self.groups = groups.of(self.shapes)
        # the frame the shape queries use: the rotation, or none for a round body
        self.all_round = bool(self.groups.round.all())
        self.frame = self.rotation
        if self.groups.round.any() and not self.all_round:
            self.frame = self.rotation.copy()
            self.frame[self.groups.round] = np.eye(self.dim)

    @classmethod
    def from_poses(cls, pairs: Sequence[tuple[Shape, Any]], groups: ShapeGroups,
                   states: Any = None) -> "BodySet":
        """From (shape, pose) pairs (``fdfem.shapes.pose.Pose``); the poses' arrays taken
        from ``states`` if that is the :class:`fdfem.ib.reconstruction.BodyStates` they
        came from."""
        shapes = [s for s, _ in pairs]
        if isinstance(states, BodyStates):
            return cls(shapes, states.position, states.rotation, groups)
        if not pairs:
            return cls(shapes, np.zeros((0, 0)), np.zeros((0, 0, 0)), groups)
        pos = np.array([np.asarray(p.position, float) for _, p in pairs])
        rot = np.array([np.asarray(p.rotation, float) for _, p in pairs])
        return cls(shapes, pos, rot, groups)

    def attribute(self, name: str) -> np.ndarray:
        """A scalar attribute of every shape, (N,) (e.g. ``bounding_radius``)."""
        return self.groups.attribute(name)

    def to_body(self, x: np.ndarray, body: np.ndarray) -> np.ndarray:
        """World points (n, dim), each of body ``body[i]``, in their body's frame (only
        translated for a round body)."""
        if self.all_round:
            return x - self.position[body]
        return np.einsum("ni,nij->nj", x - self.position[body], self.frame[body])

    def to_world(self, x: np.ndarray, body: np.ndarray) -> np.ndarray:
        """Body-frame points (n, dim) of bodies ``body`` in the world."""
        if self.all_round:
            return x + self.position[body]
        return np.einsum("nj,nij->ni", x, self.frame[body]) + self.position[body]

    def rotate(self, v: np.ndarray, body: np.ndarray) -> np.ndarray:
        """Body-frame vectors (n, dim) in world axes."""
        if self.all_round:
            return np.array(v, float)
        return np.einsum("nj,nij->ni", v, self.frame[body])

    def _grouped(self, method: str, xb: np.ndarray, body: np.ndarray, out: np.ndarray) -> np.ndarray:
        groups = self.groups.groups
        if len(groups) == 1:
            out[...] = getattr(groups[0][0], method)(xb)
            return out
        gid = self.groups.group_of[body]
        for g, (shape, _) in enumerate(groups):
            sel = np.flatnonzero(gid == g)
            if len(sel):
                out[sel] = getattr(shape, method)(xb[sel])
        return out

    def signed_distance_body(self, xb: np.ndarray, body: np.ndarray) -> np.ndarray:
        """Signed distance of body-frame points of bodies ``body``."""
        return self._grouped("signed_distance", xb, body, np.empty(len(xb)))

    def contains_body(self, xb: np.ndarray, body: np.ndarray) -> np.ndarray:
        return self._grouped("contains", xb, body, np.empty(len(xb), bool))

    def normal_body(self, xb: np.ndarray, body: np.ndarray) -> np.ndarray:
        """Body-frame outward normals at body-frame points."""
        return self._grouped("normal", xb, body, np.empty_like(xb))

    def signed_distance(self, x: np.ndarray, body: np.ndarray) -> np.ndarray:
        """Signed distance of world points to their bodies."""
        return self.signed_distance_body(self.to_body(x, body), body)

    def world_aabbs(self) -> tuple[np.ndarray, np.ndarray]:
        """World bounding boxes (N, dim) lo, hi: the boxes of the rotated body-frame
        box corners (``Pose.world_aabb``)."""
        w = np.einsum("bcj,bij->bci", self.groups.corners, self.rotation) + self.position[:, None, :]
        return w.min(axis=1), w.max(axis=1)
