"""The fused DEM sub-cycle: many velocity-Verlet steps of spheres/disks against plane
walls in one numba call (the 8000-sphere path of :class:`fdfem.dem.system.DemSystem`).

The kernels take the arrays grouped into tuples, unpacked once per call (inside the
sub-cycle the arrays are passed on one by one: a tuple per inner call would cost per
step); the layouts, built by ``DemSystem``:

- ``bodies`` = (pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia,
  mass, inv_mass, radius, is_round, force, torque): the arrays of
  :class:`fdfem.dem.rigid.RigidBodies`, force/torque the totals of the step;
- ``loads`` = (cforce, ctorque, fext, text, turn, damp, vref, dashpot): contact
  force/torque, the constant external ones (gravity, hydrodynamic), the spheres'
  pending turn (half-angle vectors summed over sub-steps, not yet applied to quat: zero
  between calls), and the squeeze dashpot of the coupling (``fdfem.coupling.squeeze``):
  per body the rate ``damp`` (3 x 3) of the force -damp (v - vref) added to cforce each step,
  vref the velocity at the start of the sub-cycle, ``dashpot`` (2, N, 3) its sum over the
  steps and its last value (all zero: no dashpot);
- ``lists`` = (select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own):
  the Verlet list with its contact histories, npairs = [pairs, (body, plane) entries of
  the near list], the scratch arrays of a rebuild, the positions at the last rebuild
  and own = [lo, hi): the bodies whose pairs (i = lo..hi-1 < j) and wall contacts this
  rank computes (all bodies serially);
- ``walls`` = (wall_p, wall_n, wall_v, near, whist): the planes (point, normal, sliding
  velocity), their near list and histories.
"""
from __future__ import annotations

import numba
import numpy as np

from fdfem.dem.integrator import FREE, drift_bodies, kick_bodies, omega_bodies
from fdfem.dem.narrow_phase import pair_forces
from fdfem.dem.pairs import build_pairs, merge_history
from fdfem.dem.quaternion import rotate_by_half_angle
from fdfem.dem.walls import near_planes, plane_wall_forces

__all__ = ["rebuild_lists", "contact_forces", "substeps", "sphere_bodies", "open_substep",
           "contact_substep", "next_substep", "has_dashpot"]


@numba.njit(cache=True)
def rebuild_lists(pos, radius, skin, lists, walls):
    """New Verlet list with carried-over history, and the near list of the planes;
    returns the new pair count, or -count if the pair arrays are too small (nothing
    changed then)."""
    select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own = lists
    wall_p, wall_n, wall_v, near, whist = walls
    m = build_pairs(pos, radius, select, skin, tmp_i, tmp_j, own[0], own[1])
    if m > tmp_i.shape[0]:
        return -m
    merge_history(pair_i, pair_j, hist, npairs[0], tmp_i, tmp_j, tmp_h, m)
    pair_i[:m] = tmp_i[:m]
    pair_j[:m] = tmp_j[:m]
    hist[:m] = tmp_h[:m]
    npairs[0] = m
    npairs[1] = near_planes(pos, radius, wall_p, wall_n, skin, near, own[0], own[1])
    ref_pos[:] = pos
    return m


@numba.njit(cache=True)
def _round_contact_forces(pos, vel, omega, radius, mass, inv_mass, is_round, cforce, ctorque,
                          pair_i, pair_j, hist, npairs, wall_p, wall_n, wall_v, near, whist, par, dt):
    """:func:`contact_forces` on unpacked arrays, what the sub-cycle calls every step:
    passing tuples of arrays to an inner kernel costs ~0.2 us per call (measured: 8
    spheres in the dem-box scene, 12 % slower per step; 1000 spheres: within noise)."""
    cforce[:] = 0.0
    ctorque[:] = 0.0
    c = pair_forces(pair_i, pair_j, hist, npairs[0], pos, vel, omega, radius, inv_mass,
                    is_round, cforce, ctorque, par, dt)
    c += plane_wall_forces(wall_p, wall_n, wall_v, near, npairs[1], whist, pos, vel, omega, radius,
                           mass, inv_mass, is_round, cforce, ctorque, par, dt)
    return c


@numba.njit(cache=True)
def contact_forces(bodies, loads, lists, walls, par, dt):
    """Sphere-sphere and sphere-plane contact forces (eqs. 8-9) into cforce/ctorque
    (zeroed first); returns the number of touching contacts."""
    (pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia, mass, inv_mass,
     radius, is_round, force, torque) = bodies
    cforce, ctorque, fext, text, turn, damp, vref, dashpot = loads
    select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own = lists
    wall_p, wall_n, wall_v, near, whist = walls
    c = _round_contact_forces(pos, vel, omega, radius, mass, inv_mass, is_round, cforce,
                              ctorque, pair_i, pair_j, hist, npairs, wall_p, wall_n, wall_v, near,
                              whist, par, dt)
    _squeeze_dashpot(vel, damp, vref, dashpot, cforce, own)
    return c


@numba.njit(cache=True)
def has_dashpot(damp, own):
    """True if a body of own[0]..own[1]-1 has a squeeze dashpot (a non-zero rate): a
    sub-cycle decides once whether its steps add one (a loop over the rates every step
    cost 3 % of a DEM-only step at N = 8000)."""
    for b in range(own[0], own[1]):
        if damp[b, 0, 0] + damp[b, 1, 1] + damp[b, 2, 2] > 0.0:
            return True
    return False


@numba.njit(cache=True, inline="always")
def _squeeze_dashpot(vel, damp, vref, dashpot, cforce, own):
    """The coupling's squeeze dashpot -D (v - vref) on the bodies own[0]..own[1]-1 into
    cforce, summed in dashpot[0] and kept as the last value in dashpot[1]
    (``fdfem.coupling.squeeze``: it vanishes while a body's velocity stays that of the
    sub-cycle's start).  D = damp[b] (3 x 3) is the exact rate (m / h)(1 - exp(-C h / m))
    of the step h for the coupling's rate tensor C, so the kicks relax v - vref by
    exp(-C h / m) whatever C."""
    for b in range(own[0], own[1]):
        if damp[b, 0, 0] + damp[b, 1, 1] + damp[b, 2, 2] > 0.0:
            for a in range(3):
                f = 0.0
                for c in range(3):
                    f -= damp[b, a, c] * (vel[b, c] - vref[b, c])
                cforce[b, a] += f
                dashpot[0, b, a] += f
                dashpot[1, b, a] = f


@numba.njit(cache=True)
def _close_step(dt, dim, pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia,
                inv_mass, force, torque, cforce, ctorque, fext, text, bodies):
    """The totals F = F_c + F_ext and the closing kick(dt/2) of a step."""
    for b in bodies:
        for a in range(3):
            force[b, a] = cforce[b, a] + fext[b, a]
            torque[b, a] = ctorque[b, a] + text[b, a]
    kick_bodies(bodies, vel, angmom, force, torque, inv_mass, motion, axis, dim, 0.5 * dt)
    omega_bodies(bodies, quat, angmom, omega, principal, motion, axis, axis_inertia, dim)


@numba.njit(cache=True)
def _open_step(dt, dim, lim, pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia,
               inv_mass, force, torque, cforce, ctorque, ref_pos, select, bodies):
    """The opening kick(dt/2) and drift of a step, the contact loads zeroed for it;
    True if a body moved by more than sqrt(lim) since ``ref_pos``."""
    kick_bodies(bodies, vel, angmom, force, torque, inv_mass, motion, axis, dim, 0.5 * dt)
    drift_bodies(bodies, pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia,
                 dim, dt)
    omega_bodies(bodies, quat, angmom, omega, principal, motion, axis, axis_inertia, dim)
    moved = False
    for b in bodies:
        for a in range(3):
            cforce[b, a] = 0.0
            ctorque[b, a] = 0.0
        if select[b]:
            d = ((pos[b, 0] - ref_pos[b, 0]) ** 2 + (pos[b, 1] - ref_pos[b, 1]) ** 2
                 + (pos[b, 2] - ref_pos[b, 2]) ** 2)
            moved = moved or d > lim
    return moved


@numba.njit(cache=True)
def sphere_bodies(motion, principal, dim):
    """Mask of the bodies the fused pass advances inline (free, 3D, isotropic: w = L/I)
    and the indices of the others (the general per-body kernels)."""
    sphere = ((motion == FREE) & (principal[:, 0] == principal[:, 1])
              & (principal[:, 1] == principal[:, 2]))
    if dim != 3:
        sphere[:] = False
    return sphere, np.flatnonzero(~sphere)


TURN_FLUSH = 1e-6   # |pending half-angle|^2 at which a sphere's turn is applied (1e-3 rad)


@numba.njit(cache=True)
def _flush_turns(quat, turn, bodies):
    """Apply and clear the pending turns of ``bodies`` (see :func:`_body_pass`)."""
    for b in bodies:
        if turn[b, 0] != 0.0 or turn[b, 1] != 0.0 or turn[b, 2] != 0.0:
            rotate_by_half_angle(quat, b, turn[b, 0], turn[b, 1], turn[b, 2])
            turn[b, 0] = turn[b, 1] = turn[b, 2] = 0.0


@numba.njit(cache=True)
def _body_pass(dt, dim, lim, sphere, others, pos, vel, quat, angmom, omega, principal, motion,
               axis, axis_inertia, inv_mass, force, torque, cforce, ctorque, fext, text, ref_pos,
               select, turn, first, stop):
    """The closing half of one step and the opening half of the next in one pass over the
    bodies (:func:`_close_step` then :func:`_open_step`, the same numbers in the same
    order per body).  Spheres (``sphere``) inline: (h F) / m, w = L/I and the turn
    exp(h L / 2I) as in the integrator's kernels (a call per body costs more than the
    work, in numba's reference counting), but summed in ``turn`` and applied when it
    exceeds TURN_FLUSH (:func:`_flush_turns` at the end); their totals F, T kept in
    registers (the sub-cycle's last :func:`_close_step` writes them); the others
    through those kernels.  Spheres are looked for in [first, stop) (a rank's range).
    Returns True if a body moved by more than sqrt(lim) since ``ref_pos``."""
    h = 0.5 * dt
    dmax = 0.0
    tmax = 0.0      # the largest pending |turn|^2
    for b in range(first, stop):
        if not sphere[b]:
            continue
        im = inv_mass[b]
        inertia = principal[b, 0]
        d = 0.0
        t2 = 0.0
        for a in range(3):
            fa = cforce[b, a] + fext[b, a]             # force/torque written at the end
            ta = ctorque[b, a] + text[b, a]
            v = vel[b, a] + h * fa * im                    # eq. (6): closing kick
            v += h * fa * im                               # opening kick of the next step
            vel[b, a] = v
            l = angmom[b, a] + h * ta
            l += h * ta
            angmom[b, a] = l
            x = pos[b, a] + dt * v
            pos[b, a] = x
            e = x - ref_pos[b, a]
            d += e * e
            w = l / inertia
            omega[b, a] = w
            # the turn exp(h L / 2I) of a sphere changes nothing but its orientation:
            # its half-angle vector (dt/2) w summed over sub-steps, applied below
            u = turn[b, a] + h * w
            turn[b, a] = u
            t2 += u * u
            cforce[b, a] = 0.0
            ctorque[b, a] = 0.0
        if select[b]:
            dmax = max(dmax, d)
        tmax = max(tmax, t2)
    if tmax > TURN_FLUSH:
        # in a pass of its own: with the rotation in the loop above (even behind this
        # rare branch) that loop took 17 instead of 9 ns a body (N = 1000-8000)
        for b in range(first, stop):
            if sphere[b] and turn[b, 0] ** 2 + turn[b, 1] ** 2 + turn[b, 2] ** 2 > TURN_FLUSH:
                rotate_by_half_angle(quat, b, turn[b, 0], turn[b, 1], turn[b, 2])
                turn[b, 0] = turn[b, 1] = turn[b, 2] = 0.0
    moved = dmax > lim
    if others.shape[0]:
        _close_step(dt, dim, pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia,
                    inv_mass, force, torque, cforce, ctorque, fext, text, others)
        moved |= _open_step(dt, dim, lim, pos, vel, quat, angmom, omega, principal, motion, axis,
                            axis_inertia, inv_mass, force, torque, cforce, ctorque, ref_pos,
                            select, others)
    return moved


@numba.njit(cache=True)
def substeps(nsteps, dt, dim, search, skin, bodies, loads, lists, walls, par, counts):
    """``nsteps`` kick-drift-force-kick steps (eq. 6 with the contacts of eqs. 8-9), the
    closing kick of one step and the opening kick and drift of the next fused into one
    pass (:func:`_body_pass`).  counts = [touching contacts, pair arrays too small
    (-needed), rebuilds].  Returns the steps completed; stops early (after the drift of
    the next step) if the pair arrays must grow: counts[1] < 0."""
    (pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia, mass, inv_mass,
     radius, is_round, force, torque) = bodies
    cforce, ctorque, fext, text, turn, damp, vref, dashpot = loads
    select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own = lists
    wall_p, wall_n, wall_v, near, whist = walls
    lim = (0.5 * skin) ** 2     # as needs_rebuild
    if nsteps <= 0:
        return 0
    damped = has_dashpot(damp, own)
    sphere, others = sphere_bodies(motion, principal, dim)
    every = np.arange(pos.shape[0])
    moved = _open_step(dt, dim, lim, pos, vel, quat, angmom, omega, principal, motion, axis,
                       axis_inertia, inv_mass, force, torque, cforce, ctorque, ref_pos, select,
                       every)
    for s in range(nsteps):
        if not contact_substep(moved, dt, search, skin, bodies, loads, lists, walls, par, counts,
                               damped):
            return s
        if s < nsteps - 1:
            moved = _body_pass(dt, dim, lim, sphere, others, pos, vel, quat, angmom, omega,
                               principal, motion, axis, axis_inertia, inv_mass, force, torque,
                               cforce, ctorque, fext, text, ref_pos, select, turn, 0,
                               pos.shape[0])
        else:
            _close_step(dt, dim, pos, vel, quat, angmom, omega, principal, motion, axis,
                        axis_inertia, inv_mass, force, torque, cforce, ctorque, fext, text, every)
            _flush_turns(quat, turn, every)
    return nsteps


# --- the sub-cycle split across ranks: one numba call per half, a reduction between ------
@numba.njit(cache=True)
def open_substep(dt, dim, skin, bodies, loads, lists, idx):
    """The opening kick(dt/2) and drift of a sub-cycle's first step (bodies ``idx``);
    True if one of them has moved by half the skin since the list was built."""
    (pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia, mass, inv_mass,
     radius, is_round, force, torque) = bodies
    cforce, ctorque, fext, text, turn, damp, vref, dashpot = loads
    select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own = lists
    return _open_step(dt, dim, (0.5 * skin) ** 2, pos, vel, quat, angmom, omega, principal,
                      motion, axis, axis_inertia, inv_mass, force, torque, cforce, ctorque,
                      ref_pos, select, idx)


@numba.njit(cache=True, inline="always")
def contact_substep(moved, dt, search, skin, bodies, loads, lists, walls, par, counts, damped):
    """A step's contacts (of this rank's bodies, ``own``) into cforce/ctorque, after a
    rebuild of the lists if ``moved``, and the squeeze dashpot if ``damped``.  False if
    the pair arrays must grow first (counts[1] = -needed; nothing changed).  Inlined into :func:`substeps` (a call with
    tuples costs 12 % of a step of 8 spheres)."""
    (pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia, mass, inv_mass,
     radius, is_round, force, torque) = bodies
    cforce, ctorque, fext, text, turn, damp, vref, dashpot = loads
    select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own = lists
    wall_p, wall_n, wall_v, near, whist = walls
    if search and moved:
        m = rebuild_lists(pos, radius, skin, lists, walls)
        counts[2] += 1
        if m < 0:
            counts[1] = m
            return False
    c = 0
    if search:
        c = pair_forces(pair_i, pair_j, hist, npairs[0], pos, vel, omega, radius, inv_mass,
                        is_round, cforce, ctorque, par, dt)
        c += plane_wall_forces(wall_p, wall_n, wall_v, near, npairs[1], whist, pos, vel, omega, radius,
                               mass, inv_mass, is_round, cforce, ctorque, par, dt)
    if damped:
        _squeeze_dashpot(vel, damp, vref, dashpot, cforce, own)
    counts[0] = c
    return True


@numba.njit(cache=True)
def next_substep(last, dt, dim, skin, sphere, others, bodies, loads, lists, idx):
    """With the step's summed contact loads: its closing kick, and unless ``last`` the
    opening kick and drift of the next (:func:`_body_pass`), of the bodies ``idx`` (=
    the ``sphere`` mask and ``others``); True if one of them has moved by half the skin
    since the list was built."""
    (pos, vel, quat, angmom, omega, principal, motion, axis, axis_inertia, mass, inv_mass,
     radius, is_round, force, torque) = bodies
    cforce, ctorque, fext, text, turn, damp, vref, dashpot = loads
    select, pair_i, pair_j, hist, npairs, tmp_i, tmp_j, tmp_h, ref_pos, own = lists
    if last:
        _close_step(dt, dim, pos, vel, quat, angmom, omega, principal, motion, axis,
                    axis_inertia, inv_mass, force, torque, cforce, ctorque, fext, text, idx)
        _flush_turns(quat, turn, idx)
        return False
    return _body_pass(dt, dim, (0.5 * skin) ** 2, sphere, others, pos, vel, quat, angmom, omega,
                      principal, motion, axis, axis_inertia, inv_mass, force, torque, cforce,
                      ctorque, fext, text, ref_pos, select, turn, own[0], own[1])

