"""Time integration of rigid bodies, eq. (6): m dv/dt = sum f, d(I w)/dt = sum t.

A step is the symmetric splitting kick(h/2) - drift(h) - forces - kick(h/2):
velocity Verlet for translation, and for rotation the torque kicks L += h/2 t
around the free-rotor drift of Dullweber, Leimkuhler & McLachlan (1997, "DLM"):
exact rotations about the principal axes 1, 2 (h/2), 3 (h), 2, 1 (h/2) that contain
the gyroscopic term.  The scheme is second order, time reversible and symplectic; it
keeps the world angular momentum of a torque-free body to round-off and its energy
bounded (no drift).  2D bodies move in the xy-plane and rotate about z.

The kernels work on the arrays of :class:`fdfem.dem.rigid.RigidBodies`, on all bodies
(``kick``, ``drift``, ``update_omega``, called from Python) or on a list of them
(``*_bodies``: the bodies that the fused DEM sub-cycle of :mod:`fdfem.dem.kernels`
does not advance inline).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from fdfem.dem.quaternion import (rotate_about_body_axis, rotate_about_world_axis,
                                  rotate_by_half_angle, rotate_to_body, rotate_to_world)

__all__ = ["FIXED", "FREE", "AXIS", "PRESCRIBED", "MOTIONS", "kick", "drift", "update_omega",
           "kick_bodies", "drift_bodies", "omega_bodies"]

# motion codes: fixed; free (6 DOF in 3D, 3 in 2D); rotation about a fixed world axis
# through the fixed centre of mass (1 DOF); v(t), w(t) prescribed
FIXED, FREE, AXIS, PRESCRIBED = 0, 1, 2, 3
MOTIONS = {"fixed": FIXED, "free": FREE, "axis": AXIS, "prescribed": PRESCRIBED}


@numba.njit(cache=True)
def _free_rotor(q, lb, inertia, h):
    """Free-rotor drift over h (DLM splitting 1, 2, 3, 2, 1): updates q and the body-frame
    angular momentum lb in place; world L is invariant under every sub-rotation."""
    for k, frac in ((0, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)):
        angle = lb[k] / inertia[k] * frac * h
        rotate_about_body_axis(q, k, angle)
        i = (k + 1) % 3
        j = (k + 2) % 3
        c, s = math.cos(angle), math.sin(angle)
        li, lj = lb[i], lb[j]
        lb[i] = c * li + s * lj  # body components turn by -angle about axis k
        lb[j] = -s * li + c * lj
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for a in range(4):
        q[a] /= n


@numba.njit(cache=True)
def kick(vel, angmom, force, torque, inv_mass, motion, axis, dim, h):
    """:func:`kick_bodies` of every body."""
    kick_bodies(np.arange(vel.shape[0]), vel, angmom, force, torque, inv_mass, motion, axis, dim, h)


@numba.njit(cache=True)
def kick_bodies(bodies, vel, angmom, force, torque, inv_mass, motion, axis, dim, h):
    """v += h F/m and L += h t (eq. (6)) for free bodies; axis bodies take the torque's
    axial part.  2D: no z motion, rotation about z only."""
    for b in bodies:
        mo = motion[b]
        if mo == FREE:
            for a in range(dim):
                vel[b, a] += h * force[b, a] * inv_mass[b]   # eq. (6), translation
            if dim == 3:
                for a in range(3):
                    angmom[b, a] += h * torque[b, a]         # eq. (6), rotation
            else:
                angmom[b, 2] += h * torque[b, 2]
        elif mo == AXIS:
            ta = torque[b, 0] * axis[b, 0] + torque[b, 1] * axis[b, 1] + torque[b, 2] * axis[b, 2]
            for a in range(3):
                angmom[b, a] += h * ta * axis[b, a]


@numba.njit(cache=True)
def drift(pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia, dim, h):
    """:func:`drift_bodies` of every body."""
    drift_bodies(np.arange(pos.shape[0]), pos, vel, quat, angmom, omega, principal, motion, axis,
                 axis_inertia, dim, h)


@numba.njit(cache=True)
def drift_bodies(bodies, pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia,
                 dim, h):
    """Positions and orientations over h: free bodies by v and the free-rotor splitting,
    axis bodies by a rotation about their axis, prescribed bodies by their (v, w)."""
    lb = np.empty(3)
    for b in bodies:
        mo = motion[b]
        if mo == FIXED:
            continue
        if mo == FREE or mo == PRESCRIBED:
            for a in range(3):
                pos[b, a] += h * vel[b, a]
        if mo == FREE:
            if dim == 3 and principal[b, 0] == principal[b, 1] == principal[b, 2]:
                # isotropic (spheres): w = L/I is constant, the exact rotation is one turn
                f = 0.5 * h / principal[b, 0]
                rotate_by_half_angle(quat, b, f * angmom[b, 0], f * angmom[b, 1], f * angmom[b, 2])
            elif dim == 3:
                rotate_to_body(quat[b], angmom[b], lb)
                _free_rotor(quat[b], lb, principal[b], h)
            else:
                rotate_about_world_axis(quat, b, 0.0, 0.0, 1.0, h * angmom[b, 2] / principal[b, 2])
        elif mo == AXIS:
            la = angmom[b, 0] * axis[b, 0] + angmom[b, 1] * axis[b, 1] + angmom[b, 2] * axis[b, 2]
            rotate_about_world_axis(quat, b, axis[b, 0], axis[b, 1], axis[b, 2],
                                    h * la / axis_inertia[b])
        else:
            wn = math.sqrt(omega[b, 0] ** 2 + omega[b, 1] ** 2 + omega[b, 2] ** 2)
            if wn > 0.0:
                rotate_about_world_axis(quat, b, omega[b, 0] / wn, omega[b, 1] / wn,
                                        omega[b, 2] / wn, h * wn)


@numba.njit(cache=True)
def update_omega(quat, angmom, omega, principal, motion, axis, axis_inertia, dim):
    """:func:`omega_bodies` of every body."""
    omega_bodies(np.arange(quat.shape[0]), quat, angmom, omega, principal, motion, axis,
                 axis_inertia, dim)


@numba.njit(cache=True)
def omega_bodies(bodies, quat, angmom, omega, principal, motion, axis, axis_inertia, dim):
    """World angular velocity w = R I^-1 R^T L (free), (L.a/I_a) a (axis), 0 (fixed);
    prescribed bodies keep the w their callables set."""
    lb = np.empty(3)
    wb = np.empty(3)
    for b in bodies:
        mo = motion[b]
        if mo == FIXED:
            omega[b, 0] = omega[b, 1] = omega[b, 2] = 0.0
        elif mo == FREE:
            if dim == 3 and principal[b, 0] == principal[b, 1] == principal[b, 2]:
                for a in range(3):
                    omega[b, a] = angmom[b, a] / principal[b, 0]
            elif dim == 3:
                rotate_to_body(quat[b], angmom[b], lb)
                for a in range(3):
                    wb[a] = lb[a] / principal[b, a]
                rotate_to_world(quat[b], wb, omega[b])
            else:
                omega[b, 0] = omega[b, 1] = 0.0
                omega[b, 2] = angmom[b, 2] / principal[b, 2]
        elif mo == AXIS:
            la = angmom[b, 0] * axis[b, 0] + angmom[b, 1] * axis[b, 1] + angmom[b, 2] * axis[b, 2]
            for a in range(3):
                omega[b, a] = la / axis_inertia[b] * axis[b, a]
