"""Rigid bodies in arrays: the state that eq. (6) advances.

All bodies of a system live in arrays of length N (the DEM moves thousands of
spheres) so that the numba kernels of :mod:`fdfem.dem.integrator` advance them all at
once.  Per body:

- position x (centre of mass), velocity v, world angular momentum L and the
  orientation quaternion q [w, x, y, z] of the body's *principal* frame
  (world = R(q) x_principal); the frame of the user's shape is recovered with
  :meth:`RigidBodies.shape_orientation`;
- a motion: ``fixed``, ``free`` (6 DOF in 3D, 3 DOF in 2D), ``axis`` (rotation about
  a fixed world axis through the fixed centre of mass, 1 DOF: the paper's pinned
  impeller) or ``prescribed`` (v(t), w(t) given as callables).

The step itself (velocity Verlet + the DLM free rotor) is :mod:`fdfem.dem.integrator`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Optional, Sequence

import numpy as np

from fdfem.dem.integrator import (AXIS, FIXED, FREE, MOTIONS, PRESCRIBED, drift, kick,
                                  update_omega)
from fdfem.dem.massprops import principal_axes
from fdfem.dem.quaternion import axis_angle_quat, matrix_to_quat, quat_multiply, quat_to_matrix

__all__ = ["FIXED", "FREE", "AXIS", "PRESCRIBED", "MOTIONS", "BodySpec", "RigidBodies", "pad3",
           "assign_array"]

VectorOfTime = Callable[[float], Sequence[float]]

# the arrays that make up the state of RigidBodies (checkpoint names, keep them stable)
STATE_ARRAYS = ("mass", "principal", "frame", "position", "velocity", "quat", "angmom", "omega",
                "motion", "axis", "axis_inertia", "radius", "round", "inv_mass", "force",
                "torque")


@dataclass
class BodySpec:
    """One rigid body as the integrator needs it (built by fdfem.dem.population from a scene).

    ``inertia`` is the tensor about the centre of mass in the shape frame (3x3; in 2D
    only I_zz = inertia[2, 2] is used); ``orientation`` is the shape frame's quaternion
    [w, x, y, z] (3D) or angle about z (2D).  ``shape`` is None for a sphere/disk of
    ``radius`` (exact narrow phase) or an object with ``signed_distance(points)`` and
    ``surface_points`` in its own frame (centred on the centre of mass); ``radius`` is
    then its bounding radius.
    """
    name: str
    mass: float
    inertia: np.ndarray
    position: Sequence[float]
    radius: float
    velocity: Sequence[float] = (0.0, 0.0, 0.0)
    angular_velocity: Sequence[float] = (0.0, 0.0, 0.0)
    orientation: Any = None
    motion: str = "free"
    axis: Sequence[float] = (0.0, 0.0, 1.0)
    shape: Any = None
    prescribed_velocity: Optional[VectorOfTime] = None
    prescribed_angular_velocity: Optional[VectorOfTime] = None


def _vec3(v: Sequence[float], dim: int) -> np.ndarray:
    out = np.zeros(3)
    vals = np.asarray(v, float).ravel()
    out[:min(3, len(vals))] = vals[:3]
    if dim == 2:
        out[2] = 0.0
    return out


def _rows3(values: Sequence[Sequence[float]], dim: int) -> np.ndarray:
    """(n, 3) rows of :func:`_vec3`, in one conversion when the rows have one length (a
    population: the set-up of 64 000 spheres spent 0.3 s in _vec3 per body)."""
    try:
        a = np.array(values, float)
    except ValueError:          # rows of different lengths
        a = None
    if a is None or a.ndim != 2:
        return np.array([_vec3(v, dim) for v in values]).reshape(len(values), 3)
    out = pad3(a[:, :3])
    if dim == 2:
        out[:, 2] = 0.0
    return out


class RigidBodies:
    """N rigid bodies in arrays (see the module docstring for the state and motions)."""

    dim: int
    names: list[str]
    mass: np.ndarray          # (N,)
    inv_mass: np.ndarray      # (N,) 1/m for free bodies, 0 for the others
    principal: np.ndarray     # (N, 3) principal moments (2D: I_zz three times)
    frame: np.ndarray         # (N, 4) quaternion principal frame -> shape frame
    position: np.ndarray      # (N, 3)
    velocity: np.ndarray      # (N, 3)
    quat: np.ndarray          # (N, 4) principal-frame orientation
    angmom: np.ndarray        # (N, 3) world angular momentum
    omega: np.ndarray         # (N, 3) world angular velocity (kept consistent)
    motion: np.ndarray        # (N,) int64 codes FIXED, FREE, AXIS, PRESCRIBED
    axis: np.ndarray          # (N, 3) unit rotation axis (AXIS bodies)
    axis_inertia: np.ndarray  # (N,) a^T I a (AXIS bodies)
    radius: np.ndarray        # (N,) contact radius (round) or bounding radius
    round: np.ndarray         # (N,) True: sphere/disk
    shapes: list[Any]
    force: np.ndarray         # (N, 3) total force of the current step
    torque: np.ndarray        # (N, 3) total torque about the centre of mass

    def __init__(self, dim: int, specs: Sequence[BodySpec]) -> None:
        if dim not in (2, 3):
            raise ValueError("dim must be 2 or 3")
        n = len(specs)
        self.dim = dim
        self.names = [s.name for s in specs]
        self.mass = np.array([s.mass for s in specs], float)
        if n and np.any(self.mass <= 0):
            raise ValueError("every body needs a positive mass")
        self.principal = np.zeros((n, 3))
        self.frame = np.zeros((n, 4))
        self.frame[:, 0] = 1.0
        self.position = np.zeros((n, 3))
        self.velocity = np.zeros((n, 3))
        self.quat = np.zeros((n, 4))
        self.angmom = np.zeros((n, 3))
        self.omega = np.zeros((n, 3))
        self.motion = np.array([MOTIONS[s.motion] for s in specs], dtype=np.int64)
        self.axis = np.zeros((n, 3))
        self.axis_inertia = np.ones(n)
        self.radius = np.array([s.radius for s in specs], float)
        self.round = np.array([s.shape is None for s in specs], dtype=bool)
        self.shapes = [s.shape for s in specs]
        self._prescribed: dict[int, tuple[Optional[VectorOfTime], Optional[VectorOfTime]]] = {}
        frames: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}   # a population: one tensor
        self.position[:] = _rows3([s.position for s in specs], dim)
        for b, s in enumerate(specs):
            inertia = np.asarray(s.inertia, float)
            if dim == 3:
                key = inertia.tobytes()
                if key not in frames:
                    moments, axes = principal_axes(inertia)
                    if np.any(moments <= 0):
                        raise ValueError(f"body '{s.name}' has a non-positive principal moment")
                    frames[key] = (moments, matrix_to_quat(axes))
                moments, self.frame[b] = frames[key]
                self.principal[b] = moments
                if s.orientation is None or len(s.orientation) == 0:
                    self.quat[b] = self.frame[b]            # the identity times the frame
                else:
                    q_shape = np.asarray(s.orientation, float)
                    self.quat[b] = quat_multiply(q_shape / np.linalg.norm(q_shape), self.frame[b])
            else:
                izz = float(inertia[2, 2]) if inertia.ndim == 2 else float(inertia)
                if izz <= 0:
                    raise ValueError(f"body '{s.name}' has a non-positive I_zz")
                self.principal[b] = izz
                angle = 0.0
                if s.orientation is not None and np.size(s.orientation) > 0:
                    angle = float(np.ravel(s.orientation)[0])
                self.quat[b] = axis_angle_quat([0, 0, 1], angle)
            if self.motion[b] == AXIS:
                a = _vec3(s.axis, 3) if dim == 3 else np.array([0.0, 0.0, 1.0])
                if np.linalg.norm(a) == 0:
                    raise ValueError(f"body '{s.name}': the rotation axis is zero")
                self.axis[b] = a / np.linalg.norm(a)
                r = quat_to_matrix(self.quat[b])
                self.axis_inertia[b] = self.axis[b] @ r @ np.diag(self.principal[b]) @ r.T @ self.axis[b]
            if self.motion[b] == PRESCRIBED:
                self._prescribed[b] = (s.prescribed_velocity, s.prescribed_angular_velocity)
        self.inv_mass = np.where(self.motion == FREE, 1.0 / np.where(self.mass > 0, self.mass, 1), 0.0)
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self._set_velocities(np.arange(n), _rows3([s.velocity for s in specs], dim),
                             _rows3([s.angular_velocity for s in specs], 3))
        self.refresh_omega()            # once: per body it made the set-up O(N^2)
        self.apply_prescribed(0.0)

    # -- state --------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.mass)

    @property
    def has_prescribed(self) -> bool:
        return bool(self._prescribed)

    def state(self) -> dict[str, Any]:
        """The arrays a checkpoint saves (copies; the same on every rank): kinematics,
        forces of the current step and the mass properties (the coupling scales them by
        its virtual-mass factor)."""
        return {name: getattr(self, name).copy() for name in STATE_ARRAYS}

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Put arrays from :meth:`state` back (into the existing arrays if their shape
        fits, else as new arrays)."""
        for name in STATE_ARRAYS:
            assign_array(self, name, state[name])

    def set_velocity(self, b: int, velocity: Sequence[float], angular_velocity: Sequence[float]) -> None:
        """Set v and w of body b (projected on what its motion allows)."""
        self._set_velocity(b, velocity, angular_velocity)
        self.refresh_omega()

    def _set_velocity(self, b: int, velocity: Sequence[float], angular_velocity: Sequence[float]) -> None:
        """:meth:`set_velocity` without the world angular velocities of all bodies."""
        self._set_velocities(np.array([b]), _vec3(velocity, self.dim)[None],
                             _vec3(angular_velocity, 3)[None])

    def _set_velocities(self, idx: np.ndarray, v: np.ndarray, w: np.ndarray) -> None:
        """v (k, 3) and w (k, 3) of the bodies ``idx``, projected on what each body's
        motion allows: none if fixed, w along its axis if pinned (v = 0), L = R I R^T w
        if free; a prescribed body keeps w as given."""
        w = np.array(w, float)
        if self.dim == 2:
            w[:, :2] = 0.0
        mo = self.motion[idx]
        fixed, pinned = idx[mo == FIXED], mo == AXIS
        moving = (mo != FIXED) & ~pinned
        if pinned.any():
            b, a = idx[pinned], self.axis[idx[pinned]]
            self.velocity[b] = 0.0
            self.angmom[b] = (self.axis_inertia[b] * np.einsum("bi,bi->b", w[pinned], a))[:, None] * a
        b, wm = idx[moving], w[moving]
        self.velocity[b] = v[moving]
        spin = wm.any(axis=1)
        self.angmom[b[~spin]] = 0.0
        if spin.any():
            r = quat_to_matrix(self.quat[b[spin]])
            body = self.principal[b[spin]] * np.einsum("bji,bj->bi", r, wm[spin])
            self.angmom[b[spin]] = np.einsum("bij,bj->bi", r, body)
        self.velocity[fixed] = 0.0
        self.angmom[fixed] = 0.0
        self.omega[fixed] = 0.0
        prescribed = mo == PRESCRIBED
        self.omega[idx[prescribed]] = w[prescribed]

    def refresh_omega(self) -> None:
        """Recompute the world angular velocity from L and q."""
        update_omega(self.quat, self.angmom, self.omega, self.principal, self.motion,
                     self.axis, self.axis_inertia, self.dim)

    def apply_prescribed(self, t: float) -> None:
        """Set v, w of prescribed bodies to their callables' values at time t."""
        for b, (vf, wf) in self._prescribed.items():
            self.velocity[b] = _vec3(vf(t), self.dim) if vf is not None else 0.0
            w = _vec3(wf(t), 3) if wf is not None else np.zeros(3)
            if self.dim == 2:
                w[:2] = 0.0
            self.omega[b] = w

    def shape_orientation(self) -> np.ndarray:
        """(N, 4) quaternions of the shape frames (world = R x_shape + position)."""
        conj = self.frame * np.array([1.0, -1.0, -1.0, -1.0])
        return quat_multiply(self.quat, conj)

    def shape_rotation(self) -> np.ndarray:
        """(N, 3, 3) rotation matrices of the shape frames."""
        return quat_to_matrix(self.shape_orientation())

    def angle(self) -> np.ndarray:
        """2D: (N,) rotation angle about z."""
        q = self.quat
        return 2.0 * np.arctan2(q[:, 3], q[:, 0])

    def world_inertia(self) -> np.ndarray:
        """(N, 3, 3) inertia tensors in the world frame."""
        r = quat_to_matrix(self.quat)
        return np.einsum("nij,nj,nkj->nik", r, self.principal, r)

    def kinetic_energy(self, per_body: bool = False) -> np.ndarray | float:
        """Translational + rotational kinetic energy 1/2 m v^2 + 1/2 w.I w (J)."""
        iw = np.einsum("nij,nj->ni", self.world_inertia(), self.omega)
        e = 0.5 * self.mass * np.einsum("ni,ni->n", self.velocity, self.velocity) \
            + 0.5 * np.einsum("ni,ni->n", self.omega, iw)
        return e if per_body else float(e.sum())

    def linear_momentum(self) -> np.ndarray:
        return (self.mass[:, None] * self.velocity).sum(axis=0)

    def angular_momentum(self, origin: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """Total angular momentum about ``origin``: sum (x - o) x m v + I w."""
        iw = np.einsum("nij,nj->ni", self.world_inertia(), self.omega)
        rel = self.position - np.asarray(origin, float)
        return (np.cross(rel, self.mass[:, None] * self.velocity) + iw).sum(axis=0)

    # -- integration ----------------------------------------------------------------
    def kick(self, h: float) -> None:
        """Half of the velocity update: v += h F/m, L += h t with the current force/torque."""
        kick(self.velocity, self.angmom, self.force, self.torque, self.inv_mass, self.motion,
             self.axis, self.dim, h)
        self.refresh_omega()

    def drift(self, h: float, t_mid: Optional[float] = None) -> None:
        """Move positions and orientations over h; prescribed bodies use v, w at t_mid."""
        if self._prescribed and t_mid is not None:
            self.apply_prescribed(t_mid)
        drift(self.position, self.velocity, self.quat, self.angmom, self.omega, self.principal,
              self.motion, self.axis, self.axis_inertia, self.dim, h)
        self.refresh_omega()

    def step(self, h: float, forces: Callable[["RigidBodies"], None], t: float = 0.0) -> None:
        """One kick-drift-kick step; ``forces(bodies)`` must fill ``force`` and ``torque``
        for the new positions (the previous step's values are used by the first kick)."""
        self.kick(0.5 * h)
        self.drift(h, t + 0.5 * h)
        forces(self)
        self.kick(0.5 * h)
        if self._prescribed:
            self.apply_prescribed(t + h)


def assign_array(obj: Any, name: str, value: Any) -> None:
    """obj.name = value: copied into the existing array if the shapes agree (views on it
    stay valid), else a copy of ``value``."""
    current = getattr(obj, name)
    value = np.asarray(value)
    if isinstance(current, np.ndarray) and current.shape == value.shape:
        current[...] = value
    else:
        setattr(obj, name, value.copy())


def pad3(a: np.ndarray) -> np.ndarray:
    """Rows of 1-3 components as (n, 3) (2D vectors get z = 0)."""
    a = np.atleast_2d(np.asarray(a, float))
    if a.shape[1] == 3:
        return a
    out = np.zeros((a.shape[0], 3))
    out[:, :a.shape[1]] = a
    return out
