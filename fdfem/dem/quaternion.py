"""Unit quaternions [w, x, y, z] of body orientations.

numpy helpers for set-up and output, and the in-place numba rotations the integrator
(:mod:`fdfem.dem.integrator`) applies every step.  Convention: world = R(q) x_body.
"""
from __future__ import annotations

import math
from typing import Sequence

import numba
import numpy as np

__all__ = ["quat_multiply", "quat_to_matrix", "matrix_to_quat", "axis_angle_quat",
           "rotate_about_body_axis", "rotate_about_world_axis", "rotate_by_half_angle",
           "rotate_to_body", "rotate_to_world"]


# --- numpy (set-up and output) -------------------------------------------------------
def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a b of quaternions [w, x, y, z] (broadcasts over rows)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(q, float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of a rotation matrix (Shepperd's method)."""
    r = np.asarray(r, float)
    tr = np.trace(r)
    cand = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
    k = int(np.argmax(cand))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q) * (1.0 if q[0] >= 0 else -1.0)


def axis_angle_quat(axis: Sequence[float], angle: float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` about ``axis``."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * a])


# --- numba (in place, per body) -------------------------------------------------------
@numba.njit(cache=True)
def rotate_about_body_axis(q, k, angle):
    """q <- q exp(angle/2 e_k): rotate the body by ``angle`` about its own axis k."""
    c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
    w, x, y, z = q[0], q[1], q[2], q[3]
    if k == 0:
        q[0], q[1], q[2], q[3] = w * c - x * s, x * c + w * s, y * c + z * s, z * c - y * s
    elif k == 1:
        q[0], q[1], q[2], q[3] = w * c - y * s, x * c - z * s, y * c + w * s, z * c + x * s
    else:
        q[0], q[1], q[2], q[3] = w * c - z * s, x * c + y * s, y * c - x * s, z * c + w * s


@numba.njit(cache=True)
def rotate_about_world_axis(q, b, ax, ay, az, angle):
    """q[b] <- exp(angle/2 a) q[b]: rotate body b by ``angle`` about the world axis a (unit)."""
    c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
    pw, px, py, pz = c, s * ax, s * ay, s * az
    w, x, y, z = q[b, 0], q[b, 1], q[b, 2], q[b, 3]
    q[b, 0] = pw * w - px * x - py * y - pz * z
    q[b, 1] = pw * x + px * w + py * z - pz * y
    q[b, 2] = pw * y - px * z + py * w + pz * x
    q[b, 3] = pw * z + px * y - py * x + pz * w


@numba.njit(cache=True, inline="always")
def rotate_by_half_angle(q, b, ux, uy, uz):
    """q[b] <- exp(u) q[b], u = (angle/2) a: rotate body b by |2u| about the world axis
    u/|u|.  For |u|^2 < 1e-5 (a DEM step's turn) cos|u| and sin|u|/|u| are their Taylor
    series to |u|^4 (the next terms < 1.4e-18, below round-off): no sqrt, no
    trigonometry."""
    u2 = ux * ux + uy * uy + uz * uz
    if u2 < 1e-5:
        c = 1.0 - u2 * (0.5 - u2 * (1.0 / 24.0))
        sinc = 1.0 - u2 * (1.0 / 6.0 - u2 * (1.0 / 120.0))
    else:
        un = math.sqrt(u2)
        c = math.cos(un)
        sinc = math.sin(un) / un
    pw, px, py, pz = c, sinc * ux, sinc * uy, sinc * uz
    w, x, y, z = q[b, 0], q[b, 1], q[b, 2], q[b, 3]
    q[b, 0] = pw * w - px * x - py * y - pz * z
    q[b, 1] = pw * x + px * w + py * z - pz * y
    q[b, 2] = pw * y - px * z + py * w + pz * x
    q[b, 3] = pw * z + px * y - py * x + pz * w


@numba.njit(cache=True)
def rotate_to_body(q, v, out):
    """out = R(q)^T v (world -> body frame)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = (1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y + w * z) * v[1] + 2 * (x * z - w * y) * v[2]
    out[1] = 2 * (x * y - w * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z + w * x) * v[2]
    out[2] = 2 * (x * z + w * y) * v[0] + 2 * (y * z - w * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2]


@numba.njit(cache=True)
def rotate_to_world(q, v, out):
    """out = R(q) v (body -> world frame)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = (1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y - w * z) * v[1] + 2 * (x * z + w * y) * v[2]
    out[1] = 2 * (x * y + w * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z - w * x) * v[2]
    out[2] = 2 * (x * z - w * y) * v[0] + 2 * (y * z + w * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2]
