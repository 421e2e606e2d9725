"""Narrow phase: which candidate contacts touch, where, and their forces (eqs. 8-9).

- spheres/disks against each other: exact, over the Verlet list (numba,
  :func:`pair_forces`);
- point contacts (:func:`point_forces`): a body pushed along a normal at a point, by
  another body or by a static wall; used by
- curved walls against spheres/disks (:func:`curved_wall_forces`), and
- bodies with a ``shape`` (``signed_distance`` and ``surface_points`` in the body
  frame, negative inside) by sampling (:func:`shaped_forces`): every surface point of
  one body inside the other (or behind a wall) is a point contact, its normal the
  other's SDF gradient; a sphere against a shape is one point contact at its centre's
  closest surface point.

Point contacts keep their history (eqs. 8-9) in a dict by key ("w", body, wall),
("s", sphere, shape) or ("p", body, other): one row per surface point.  A moving wall
(``velocity(points)``, e.g. a driven lid) is a partner with that velocity at the
contact point: its tangential relative velocity is what spins a touching body up.
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

import numba
import numpy as np

from fdfem.dem.contact_law import HIST, apply_force, contact_force
from fdfem.dem.rigid import RigidBodies, pad3
from fdfem.dem.walls import wall_velocity

__all__ = ["pair_forces", "point_forces", "curved_wall_forces", "shaped_forces",
           "shape_normals", "PointContacts"]


# --- numba -----------------------------------------------------------------------------
@numba.njit(cache=True)
def pair_forces(pair_i, pair_j, hist, npairs, pos, vel, omega, radius, inv_mass, is_round,
                force, torque, par, dt):
    """Sphere-sphere (disk-disk) contacts of the Verlet list; adds to force/torque and
    returns the number of touching pairs."""
    touching = 0
    for p in range(npairs):
        i = pair_i[p]
        j = pair_j[p]
        d0 = pos[j, 0] - pos[i, 0]
        d1 = pos[j, 1] - pos[i, 1]
        d2 = pos[j, 2] - pos[i, 2]
        rs = radius[i] + radius[j]
        dist2 = d0 * d0 + d1 * d1 + d2 * d2
        # apart without a history first: 9 in 10 pairs of the list (the round test
        # before it cost 12 % of this loop at N = 8000)
        if dist2 >= rs * rs and hist[p, 0] == 0.0 and hist[p, 1] == 0.0:
            continue
        if not (is_round[i] and is_round[j]):
            continue
        im = inv_mass[i] + inv_mass[j]
        if im == 0.0:
            continue
        dist = math.sqrt(dist2)
        delta = rs - dist
        n0, n1, n2 = d0 / dist, d1 / dist, d2 / dist  # from i (B) to j (A)
        dc = delta if delta > 0.0 else 0.0
        ai = radius[i] - 0.5 * dc
        aj = radius[j] - 0.5 * dc
        ri0, ri1, ri2 = ai * n0, ai * n1, ai * n2
        rj0, rj1, rj2 = -aj * n0, -aj * n1, -aj * n2
        wi0, wi1, wi2 = omega[i, 0], omega[i, 1], omega[i, 2]
        wj0, wj1, wj2 = omega[j, 0], omega[j, 1], omega[j, 2]
        vr0 = vel[j, 0] + wj1 * rj2 - wj2 * rj1 - (vel[i, 0] + wi1 * ri2 - wi2 * ri1)
        vr1 = vel[j, 1] + wj2 * rj0 - wj0 * rj2 - (vel[i, 1] + wi2 * ri0 - wi0 * ri2)
        vr2 = vel[j, 2] + wj0 * rj1 - wj1 * rj0 - (vel[i, 2] + wi0 * ri1 - wi1 * ri0)
        r_eff = radius[i] * radius[j] / rs
        f0, f1, f2, fn = contact_force(delta, n0, n1, n2, vr0, vr1, vr2, 1.0 / im, r_eff, hist, p,
                                       par, dt)  # eqs. (8)-(9)
        apply_force(j, f0, f1, f2, rj0, rj1, rj2, force, torque)
        apply_force(i, -f0, -f1, -f2, ri0, ri1, ri2, force, torque)
        if delta > 0.0:
            touching += 1
    return touching


@numba.njit(cache=True)
def point_forces(a_idx, b_idx, delta, normal, point, wall_vel, hist, pos, vel, omega, radius,
                 inv_mass, force, torque, par, dt):
    """Point contacts (general shapes, curved walls): body a_idx[k] is pushed along
    normal[k] by body b_idx[k] (-1: a wall moving with ``wall_vel[k]`` there) at
    ``point[k]``; returns the count."""
    touching = 0
    for k in range(a_idx.shape[0]):
        a = a_idx[k]
        b = b_idx[k]
        im = inv_mass[a] + (inv_mass[b] if b >= 0 else 0.0)
        if im == 0.0:
            continue
        n0, n1, n2 = normal[k, 0], normal[k, 1], normal[k, 2]
        ra0, ra1, ra2 = point[k, 0] - pos[a, 0], point[k, 1] - pos[a, 1], point[k, 2] - pos[a, 2]
        vr0 = vel[a, 0] + omega[a, 1] * ra2 - omega[a, 2] * ra1
        vr1 = vel[a, 1] + omega[a, 2] * ra0 - omega[a, 0] * ra2
        vr2 = vel[a, 2] + omega[a, 0] * ra1 - omega[a, 1] * ra0
        r_eff = radius[a]
        if b >= 0:
            rb0, rb1, rb2 = point[k, 0] - pos[b, 0], point[k, 1] - pos[b, 1], point[k, 2] - pos[b, 2]
            vr0 -= vel[b, 0] + omega[b, 1] * rb2 - omega[b, 2] * rb1
            vr1 -= vel[b, 1] + omega[b, 2] * rb0 - omega[b, 0] * rb2
            vr2 -= vel[b, 2] + omega[b, 0] * rb1 - omega[b, 1] * rb0
            r_eff = radius[a] * radius[b] / (radius[a] + radius[b])
        else:                                    # v_A - v_wall at the contact point
            vr0 -= wall_vel[k, 0]
            vr1 -= wall_vel[k, 1]
            vr2 -= wall_vel[k, 2]
        f0, f1, f2, fn = contact_force(delta[k], n0, n1, n2, vr0, vr1, vr2, 1.0 / im, r_eff,
                                       hist, k, par, dt)  # eqs. (8)-(9)
        apply_force(a, f0, f1, f2, ra0, ra1, ra2, force, torque)
        if b >= 0:
            apply_force(b, -f0, -f1, -f2, rb0, rb1, rb2, force, torque)
        if delta[k] > 0.0:
            touching += 1
    return touching


# --- curved walls ------------------------------------------------------------------
def curved_wall_forces(bodies: RigidBodies, walls: Sequence[Any], near: np.ndarray,
                       hist: np.ndarray, force: np.ndarray, torque: np.ndarray,
                       par: np.ndarray, dt: float) -> int:
    """Spheres/disks against walls given by ``distance`` (not planes): one point contact
    per body near wall w (``near[:, w]`` from the last rebuild, or a live history in
    ``hist[w]``).  Adds to force/torque; returns the number of touching contacts."""
    b = bodies
    c = 0
    for w, wall in enumerate(walls):
        h = hist[w]
        idx = np.flatnonzero(b.round & (near[:, w] | (h[:, 0] > 0) | (h[:, 1] > 0)))
        if len(idx) == 0:
            continue
        both = getattr(wall, "distance_and_velocity", None)    # one search for both (mesh walls)
        if both is not None:
            d, nrm, vw = both(b.position[idx])
        else:
            d, nrm = wall.distance(b.position[idx])
        nrm = pad3(nrm)
        delta = b.radius[idx] - d
        point = b.position[idx] - (b.radius[idx] - 0.5 * np.maximum(delta, 0))[:, None] * nrm
        rows = h[idx].copy()
        if both is None:
            vw = wall_velocity(wall, point)
        vw = np.zeros((len(idx), 3)) if vw is None else vw
        c += point_forces(idx.astype(np.int64), np.full(len(idx), -1, np.int64), delta, nrm,
                          point, vw, rows, b.position, b.velocity, b.omega, b.radius, b.inv_mass,
                          force, torque, par, dt)
        hist[w, idx] = rows
    return c


# --- shaped bodies (sampled) -------------------------------------------------------------
class PointContacts(NamedTuple):
    """Candidate point contacts of body ``a`` pushed by ``b`` (-1: a wall): overlap
    ``delta`` (k,), unit ``normal`` (k, 3) towards a, contact ``point`` (k, 3), and the
    velocity (k, 3) of a moving wall there (None: at rest, or b is a body)."""
    key: tuple
    a: int
    b: int
    delta: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    wall_vel: np.ndarray | None = None


def world_points(bodies: RigidBodies, rot: np.ndarray, i: int) -> np.ndarray:
    """The surface sample points of body i in world coordinates."""
    sp = np.asarray(bodies.shapes[i].surface_points, float)
    return bodies.position[i] + pad3(sp) @ rot[i].T


def to_body_frame(bodies: RigidBodies, rot: np.ndarray, i: int, pts: np.ndarray) -> np.ndarray:
    """World points in the shape frame of body i (2D: two components)."""
    return ((pts - bodies.position[i]) @ rot[i])[:, :bodies.dim]


def normals_in_world(bodies: RigidBodies, rot: np.ndarray, i: int,
                     pts_local: np.ndarray) -> np.ndarray:
    """Outward normals of body i's shape at body-frame points, in world coordinates."""
    nl = shape_normals(bodies.shapes[i], pts_local, bodies.radius[i])
    return pad3(nl) @ rot[i].T


def shaped_wall_contacts(bodies: RigidBodies, rot: np.ndarray, shaped: np.ndarray,
                         walls: Sequence[Any], skin: float,
                         history: dict[tuple, np.ndarray]) -> list[PointContacts]:
    """Surface points of the free shaped bodies against every wall whose distance from
    the body's centre is within bounding radius + skin (or that still has a history)."""
    b = bodies
    out: list[PointContacts] = []
    for i in shaped:
        if b.inv_mass[i] == 0.0 or not walls:
            continue
        pts = world_points(b, rot, i)
        for w, wall in enumerate(walls):
            key = ("w", i, w)
            dc, _ = wall.distance(b.position[i][None])
            if dc[0] - b.radius[i] > skin and key not in history:
                continue
            d, nrm = wall.distance(pts)
            nrm = pad3(nrm)
            point = pts - 0.5 * d[:, None] * nrm
            out.append(PointContacts(key, i, -1, -d, nrm, point, wall_velocity(wall, point)))
    return out


def shaped_pair_contacts(bodies: RigidBodies, rot: np.ndarray, pair_i: np.ndarray,
                         pair_j: np.ndarray) -> list[PointContacts]:
    """Pairs (i, j) with a shaped body whose bounding spheres overlap: the points of one
    inside the other push it out (a sphere: its centre's closest point)."""
    b = bodies
    out: list[PointContacts] = []
    for i, j in zip(pair_i, pair_j):
        i, j = int(i), int(j)
        if np.linalg.norm(b.position[j] - b.position[i]) > b.radius[i] + b.radius[j]:
            continue
        for a_, b_ in ((i, j), (j, i)):  # points of a_ inside b_ push a_ out of b_
            if b.round[b_]:
                continue
            if b.round[a_]:
                cl = to_body_frame(b, rot, b_, b.position[a_][None])
                s = b.shapes[b_].signed_distance(cl)
                nrm = normals_in_world(b, rot, b_, cl)
                delta = b.radius[a_] - s
                point = b.position[a_] - (b.radius[a_] - 0.5 * np.maximum(delta, 0))[:, None] * nrm
                out.append(PointContacts(("s", a_, b_), a_, b_, delta, nrm, point))
            else:
                pts = world_points(b, rot, a_)
                pl = to_body_frame(b, rot, b_, pts)
                s = b.shapes[b_].signed_distance(pl)
                nrm = normals_in_world(b, rot, b_, pl)
                out.append(PointContacts(("p", a_, b_), a_, b_, -s, nrm, pts - 0.5 * s[:, None] * nrm))
    return out


def point_contact_forces(contacts: Sequence[PointContacts], history: dict[tuple, np.ndarray],
                         bodies: RigidBodies, force: np.ndarray, torque: np.ndarray,
                         par: np.ndarray, dt: float) -> int:
    """Forces of the touching points of ``contacts`` (or those whose overlap history is
    still live: the dashpot's second-order rate needs two steps after separation);
    updates ``history`` (drops the contacts that ended).  Returns the touching count."""
    b = bodies
    a_idx, b_idx, deltas, normals, points, wall_vels, rows, keys = [], [], [], [], [], [], [], []
    for key, a_, b_, delta, nrm, point, wall_vel in contacts:
        old = history.get(key)
        k = len(delta)
        h = old if old is not None and len(old) == k else np.zeros((k, HIST))
        act = (delta > 0) | (h[:, 0] > 0) | (h[:, 1] > 0)
        if not act.any():
            history.pop(key, None)
            continue
        sel = np.flatnonzero(act)
        a_idx.append(np.full(len(sel), a_, np.int64))
        b_idx.append(np.full(len(sel), b_, np.int64))
        deltas.append(delta[sel])
        normals.append(nrm[sel])
        points.append(point[sel])
        wall_vels.append(np.zeros((len(sel), 3)) if wall_vel is None else wall_vel[sel])
        rows.append(h[sel].copy())
        keys.append((key, k, sel, h))
    if not keys:
        return 0
    rows_all = np.concatenate(rows)
    c = point_forces(np.concatenate(a_idx), np.concatenate(b_idx), np.concatenate(deltas),
                     np.ascontiguousarray(np.concatenate(normals)),
                     np.ascontiguousarray(np.concatenate(points)),
                     np.ascontiguousarray(np.concatenate(wall_vels)), rows_all, b.position,
                     b.velocity, b.omega, b.radius, b.inv_mass, force, torque, par, dt)
    live = {k[0] for k in keys}
    for key in list(history):
        if key not in live:
            del history[key]
    start = 0
    for key, k, sel, h in keys:
        h = h.copy()
        h[sel] = rows_all[start:start + len(sel)]
        start += len(sel)
        history[key] = h
    return int(c)


def shaped_forces(bodies: RigidBodies, shaped: np.ndarray, walls: Sequence[Any], skin: float,
                  pair_i: np.ndarray, pair_j: np.ndarray, history: dict[tuple, np.ndarray],
                  force: np.ndarray, torque: np.ndarray, par: np.ndarray, dt: float) -> int:
    """Sampled narrow phase of the bodies with a shape (indices ``shaped``) against the
    walls and in the candidate pairs (pair_i, pair_j); adds to force/torque and returns
    the number of touching point contacts."""
    rot = bodies.shape_rotation()
    contacts = (shaped_wall_contacts(bodies, rot, shaped, walls, skin, history)
                + shaped_pair_contacts(bodies, rot, pair_i, pair_j))
    if not contacts:
        history.clear()
        return 0
    return point_contact_forces(contacts, history, bodies, force, torque, par, dt)


def shape_normals(shape: Any, points: np.ndarray, scale: float) -> np.ndarray:
    """Unit outward normals (body frame) of a shape's SDF at ``points``: its own
    ``normal(points)`` if it has one, else central differences of ``signed_distance``."""
    own = getattr(shape, "normal", None)
    if callable(own):
        n = np.asarray(own(points), float)
    else:
        h = 1e-5 * scale
        n = np.empty_like(points)
        for a in range(points.shape[1]):
            e = np.zeros(points.shape[1])
            e[a] = h
            n[:, a] = (shape.signed_distance(points + e) - shape.signed_distance(points - e)) / (2 * h)
    norm = np.linalg.norm(n, axis=1)
    return n / np.where(norm > 0, norm, 1.0)[:, None]
