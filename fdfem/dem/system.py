"""The DEM system: rigid bodies (eq. 6) + contacts (eqs. 8, 9) sub-cycled in a fluid step.

:class:`DemSystem` owns a :class:`fdfem.dem.rigid.RigidBodies`, a
:class:`fdfem.dem.contact_law.ContactModel` and the walls, and the arrays of the
contacts: the Verlet pair list and its histories (grown when it fills up), the
near lists of the walls, the point-contact histories of shaped bodies.
``advance(dt_fluid, F, T)`` holds the hydrodynamic force/torque of the coupling
constant and takes ceil(dt_fluid / dt_dem) velocity-Verlet sub-steps,
dt_dem = t_c / substeps_per_contact (the shortest contact duration of the scene),
independent of the fluid step.

Two paths: if every body is a sphere/disk, walls are planes and nothing is
prescribed, a whole sub-cycle is one numba call (:func:`fdfem.dem.kernels.substeps`,
the 8000-sphere DEM path); else each sub-step runs from Python with the same kernels
plus the sampled narrow phase of general shapes and curved walls
(:mod:`fdfem.dem.narrow_phase`).

Ranks: between calls of ``advance`` every rank of an MPI run holds all bodies in the
same state (the coupling sums the hydrodynamic forces over ranks before calling it).
Given a communicator of more than one rank (and SPLIT_MIN_BODIES bodies per rank), the
fused path splits the sub-cycle: each
rank computes the contacts of its range of bodies and integrates those, with ghost
bodies exchanged per step, and all bodies are gathered at the end
(:mod:`fdfem.dem.split`).  ``state()`` gathers the contacts of all ranks (a checkpoint
holds the serial lists), ``load_state`` keeps a rank's own.  Elsewhere (the Python
path) every rank computes everything.
"""
from __future__ import annotations

import math
import time
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from fdfem.dem.contact_law import HIST, ContactModel
from fdfem.dem.integrator import FREE
from fdfem.dem.kernel_call import KernelCall
from fdfem.dem.kernels import (contact_forces, open_substep, rebuild_lists, sphere_bodies,
                               substeps)
from fdfem.dem.narrow_phase import curved_wall_forces, shaped_forces
from fdfem.dem.pairs import needs_rebuild
from fdfem.dem.rigid import RigidBodies, assign_array, pad3
from fdfem.dem.split import BODY_WORK, PAIR_WORK, TOUCH_WORK, GhostExchange
from fdfem.dem.walls import PlaneWall
from fdfem.scene.config import ConfigError

__all__ = ["DemSystem", "MAX_DEM_STEPS", "SKIN_FRACTION", "SPLIT_MIN_BODIES"]

MAX_DEM_STEPS = 1e8  # more DEM sub-steps than this for a scene is a stiffness mistake
SKIN_FRACTION = 0.2  # Verlet skin / smallest radius
# the sub-cycle is split across ranks only with at least this many bodies per rank: it
# syncs the ranks every DEM step, which costs more than it saves for fewer (dem-box,
# 0.05 s, split forced on 2 ranks against 1 rank: 500 spheres 0.60 / 0.32 s, 1000 0.72 /
# 0.71, 2000 1.11 / 1.32, 4000 2.21 / 3.00)
SPLIT_MIN_BODIES = 1000

# the state of a DemSystem (checkpoint names, keep them stable): the contact arrays and
# histories, the loads of the current step, the counters
STATE_ARRAYS = ("gravity", "par", "select", "pair_i", "pair_j", "hist", "npairs", "wall_p",
                "wall_n", "near", "whist", "curved_near", "curved_hist", "ref_pos", "cforce",
                "ctorque", "fext", "text", "counts", "_shaped")
SHAPED_STATE_ARRAYS = ("_shaped_pairs",)   # only of systems with shaped bodies
STATE_SCALARS = {"time": float, "steps_taken": int, "num_contacts": int, "rebuilds": int}


def _split_kernels() -> Any:
    """:mod:`fdfem.dem.split_kernels`, imported on first use (it loads the MPI library
    into numba's linker), or None where no MPI library can be found in the process (then
    the sub-cycle is not split: every rank runs it whole, and the drivers say so)."""
    try:
        from fdfem.dem import split_kernels
    except (ImportError, OSError):      # pragma: no cover - mpi4py always links one
        return None
    return split_kernels


class DemSystem:
    """Bodies, contact law, walls and gravity, advanced by sub-cycled DEM steps."""

    bodies: RigidBodies
    model: ContactModel
    gravity: np.ndarray
    dt: float                   # DEM step
    contact_duration: float     # shortest t_c of the scene
    time: float
    steps_taken: int
    num_contacts: int           # touching contacts after the last step
    search: bool                # contact detection at all

    def __init__(self, bodies: RigidBodies, contact_model: ContactModel,
                 walls: Sequence[Any] = (), gravity: Sequence[float] = (0.0, 0.0, 0.0),
                 dt: Optional[float] = None, t_end: Optional[float] = None,
                 skin: Optional[float] = None, comm: Any = None,
                 split_min_bodies: int = SPLIT_MIN_BODIES) -> None:
        self.bodies = b = bodies
        self.model = contact_model
        self.gravity = np.zeros(3)
        g = np.asarray(gravity, float).ravel()
        self.gravity[:min(3, g.size)] = g[:3]
        if b.dim == 2:
            self.gravity[2] = 0.0
        self.plane_walls = [w for w in walls if isinstance(w, PlaneWall)]
        self.curved_walls = [w for w in walls if not isinstance(w, PlaneWall)]
        self.walls = self.plane_walls + self.curved_walls
        self.par = contact_model.parameters()
        free = b.motion == FREE
        self.search = bool(contact_model.enabled and b.n > 0 and (b.n > 1 or self.walls))
        self.contact_duration = self._shortest_contact_duration()
        k = contact_model.stiffness
        if dt is None:
            dt = self.contact_duration / contact_model.substeps_per_contact
        elif dt > self.contact_duration / 5.0:
            raise ConfigError(f"dem.dt = {dt:.3g} s exceeds contact_duration/5 = "
                              f"{self.contact_duration / 5:.3g} s (contact.stiffness = {k:g} N/m)")
        self.dt = float(dt)
        if t_end is not None and t_end / self.dt > MAX_DEM_STEPS:
            raise ConfigError(
                f"contact.stiffness = {k:g} N/m gives contact_duration t_c = "
                f"{self.contact_duration:.3g} s, a DEM step of {self.dt:.3g} s and "
                f"{t_end / self.dt:.3g} DEM steps to t_end = {t_end:g} s (absurd; > "
                f"{MAX_DEM_STEPS:.0e}): lower the stiffness")
        self.time = 0.0
        self.steps_taken = 0
        self.num_contacts = 0
        self.rebuilds = 0
        rmin = float(b.radius[free].min()) if free.any() else float(b.radius.min() if b.n else 1.0)
        self.skin = float(skin) if skin is not None else SKIN_FRACTION * rmin
        n = b.n
        self.select = np.ones(n, dtype=bool)
        cap = max(64, 8 * n)
        self.pair_i = np.zeros(cap, np.int64)
        self.pair_j = np.zeros(cap, np.int64)
        self.hist = np.zeros((cap, HIST))
        self._tmp = (np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, HIST)))
        self.npairs = np.zeros(2, np.int64)
        self.wall_p = np.array([w.point for w in self.plane_walls], float).reshape(-1, 3)
        self.wall_n = np.array([w.normal for w in self.plane_walls], float).reshape(-1, 3)
        self.wall_v = np.zeros_like(self.wall_n)      # sliding planes: refreshed by advance
        self._plane_velocities()
        self.near = np.zeros(n * len(self.plane_walls), np.int64)
        self.whist = np.zeros((n * len(self.plane_walls), HIST))
        self.curved_near = np.zeros((n, len(self.curved_walls)), dtype=bool)
        self.curved_hist = np.zeros((len(self.curved_walls), n, HIST))
        self.point_hist: dict[tuple, np.ndarray] = {}
        self.ref_pos = b.position.copy()
        self._contact_loads = np.zeros((2, n, 3))   # one buffer for the reduction over ranks
        self.cforce = self._contact_loads[0]
        self.ctorque = self._contact_loads[1]
        self.fext = np.zeros((n, 3))
        self.text = np.zeros((n, 3))
        self.turn = np.zeros((n, 3))    # spheres' pending turn in a sub-cycle (kernels._body_pass)
        # the coupling's squeeze dashpot (advance(damping=...)): rate, reference velocity,
        # [sum over the steps, last value] of its force; zero rates: no dashpot
        self.damp = np.zeros((n, 3, 3))
        self.vref = np.zeros((n, 3))
        self.dashpot = np.zeros((2, n, 3))
        self.damping_impulse = np.zeros((n, 3))   # of the last advance
        self.counts = np.zeros(3, np.int64)
        # the kernels that take the tuples of arrays below, typed once for these arrays
        self._rebuild_lists, self._contact_forces, self._substeps = (
            KernelCall(rebuild_lists), KernelCall(contact_forces), KernelCall(substeps))
        self._open_substep = KernelCall(open_substep)
        self.fast = bool(b.round.all() and not self.curved_walls and not b.has_prescribed)
        split = (comm is not None and comm.size > 1 and self.fast and self.search
                 and n >= split_min_bodies * comm.size)
        kernels = _split_kernels() if split else None
        self.comm = comm if kernels is not None else None
        self.split = GhostExchange(self.comm, n) if self.comm else None
        if self.split:
            self._pack_ghosts = kernels.pack_ghosts
            self._split_steps = KernelCall(kernels.split_steps)
            self._balanced_at = 0.0     # this rank's step + rebuild seconds at the last _balance
        self.own = self.split.own if self.split else np.array([0, n], np.int64)
        self._shaped = np.flatnonzero(~b.round)
        self._shaped_pairs = np.zeros(0, np.int64)   # Verlet-list rows with a shaped body
        if self.search:
            self._rebuild()
            self._check_initial_overlaps()
        if self.split:
            self.split.set_ghosts(self.pair_i[:self.npairs[0]], self.pair_j[:self.npairs[0]])
        self._set_external(None, None)
        self._prime_forces()
        self._totals()

    # -- set-up -----------------------------------------------------------------------
    def _prime_forces(self) -> None:
        """Initial contact forces as if the initial overlaps had been there before
        (no dashpot kick from the overlap history starting at zero)."""
        self._forces()
        hists = [self.hist[:self.npairs[0]], self.whist,
                 self.curved_hist.reshape(-1, HIST)] + list(self.point_hist.values())
        for h in hists:
            h[:, 1] = h[:, 0]
            h[:, 2:] = 0.0
        self._forces()
    def _shortest_contact_duration(self) -> float:
        b = self.bodies
        free = b.motion == FREE
        masses = np.sort(b.mass[free]) if free.any() else np.sort(b.mass)
        radii = np.sort(b.radius)
        if len(masses) == 0:
            return math.inf
        cands = [(masses[0], radii[0])]  # wall / fixed-body contact: m_eff = m
        if len(masses) > 1:
            cands.append((masses[0] * masses[1] / (masses[0] + masses[1]),
                          radii[0] * radii[min(1, len(radii) - 1)] / (radii[0] + radii[min(1, len(radii) - 1)])))
        return min(self.model.contact_duration(m, r) for m, r in cands)

    def _check_initial_overlaps(self) -> None:
        """ConfigError on the first pair of round bodies that overlap (on every rank)."""
        b = self.bodies
        found = ""
        for p in range(self.npairs[0]):
            i, j = self.pair_i[p], self.pair_j[p]
            if not (b.round[i] and b.round[j]):
                continue
            gap = np.linalg.norm(b.position[j] - b.position[i]) - b.radius[i] - b.radius[j]
            if gap < -1e-12 * (b.radius[i] + b.radius[j]):
                found = f"bodies '{b.names[i]}' and '{b.names[j]}' overlap at the start by {-gap:.3g} m"
                break
        if self.comm:
            found = next((f for f in self.comm.allgather(found) if f), "")
        if found:
            raise ConfigError(found)

    def _rebuild(self) -> None:
        b = self.bodies
        while True:
            m = self._rebuild_lists(b.position, b.radius, self.skin, self._lists(), self._walls())
            if m >= 0:
                break
            self._grow(-m)
        self.rebuilds += 1
        if self.curved_walls:
            for w, wall in enumerate(self.curved_walls):
                d, _ = wall.distance(b.position[:, :3])
                self.curved_near[:, w] = d - b.radius < self.skin
        if len(self._shaped):
            sh = np.isin(self.pair_i[:self.npairs[0]], self._shaped) | \
                np.isin(self.pair_j[:self.npairs[0]], self._shaped)
            self._shaped_pairs = np.flatnonzero(sh)

    def _grow(self, needed: int) -> None:
        cap = int(needed * 1.5) + 64
        m = self.npairs[0]
        pi, pj, ph = np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, HIST))
        pi[:m], pj[:m], ph[:m] = self.pair_i[:m], self.pair_j[:m], self.hist[:m]
        self.pair_i, self.pair_j, self.hist = pi, pj, ph
        self._tmp = (np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, HIST)))

    def _set_external(self, force: Optional[np.ndarray], torque: Optional[np.ndarray]) -> None:
        b = self.bodies
        self.fext[:] = b.mass[:, None] * self.gravity
        if force is not None and np.size(force):
            self.fext += pad3(np.asarray(force, float).reshape(b.n, -1))
        self.text[:] = 0.0
        if torque is not None and np.size(torque):
            t = np.asarray(torque, float)
            if b.dim == 2 and t.ndim == 1:  # 2D torques may come as scalars per body
                self.text[:, 2] = t
            else:
                self.text += pad3(t.reshape(b.n, -1))
        if b.dim == 2:
            self.fext[:, 2] = 0.0

    def _totals(self) -> None:
        self.bodies.force[:] = self.cforce + self.fext
        self.bodies.torque[:] = self.ctorque + self.text

    # -- forces (Python path) ----------------------------------------------------------
    def _forces(self) -> int:
        """Contact forces into cforce/ctorque at the current state; returns the count."""
        b = self.bodies
        if not self.search:
            self.cforce[:] = 0.0
            self.ctorque[:] = 0.0
            return 0
        c = self._contact_forces(self._body_arrays(), self._loads(), self._lists(),
                                 self._walls(), self.par, self.dt)
        if self.comm:
            c = self._sum_over_ranks(c)
        if self.curved_walls:
            c += curved_wall_forces(b, self.curved_walls, self.curved_near, self.curved_hist,
                                    self.cforce, self.ctorque, self.par, self.dt)
        if len(self._shaped):
            c += shaped_forces(b, self._shaped, self.walls, self.skin,
                               self.pair_i[self._shaped_pairs], self.pair_j[self._shaped_pairs],
                               self.point_hist, self.cforce, self.ctorque, self.par, self.dt)
        self.num_contacts = int(c)
        return int(c)

    # -- kernel arguments (see fdfem.dem.kernels) ------------------------------------------
    def _sum_over_ranks(self, count: int) -> int:
        """The contact loads of every body from its owner (whose are complete: it
        computes every contact of its bodies); the number of touching contacts."""
        from mpi4py import MPI
        lo, hi = self.own
        self._contact_loads[:, :lo] = 0.0
        self._contact_loads[:, hi:] = 0.0
        self.comm.Allreduce(MPI.IN_PLACE, self._contact_loads)
        return self._touching()

    def _touching(self) -> int:
        """Touching contacts over all ranks (a pair counted by the rank of its i), from
        the overlaps the last force evaluation stored in the histories."""
        lo, hi = self.own
        m, k = int(self.npairs[0]), int(self.npairs[1])
        pairs = np.count_nonzero((self.hist[:m, 0] > 0.0) & (self.pair_i[:m] >= lo))
        walls = np.count_nonzero(self.whist[self.near[:k], 0] > 0.0)
        return int(self.comm.allreduce(int(pairs + walls)))

    def _body_arrays(self) -> tuple:
        b = self.bodies
        return (b.position, b.velocity, b.quat, b.angmom, b.omega, b.principal, b.motion, b.axis,
                b.axis_inertia, b.mass, b.inv_mass, b.radius, b.round, b.force, b.torque)

    def _loads(self) -> tuple:
        return (self.cforce, self.ctorque, self.fext, self.text, self.turn, self.damp, self.vref,
                self.dashpot)

    def _lists(self) -> tuple:
        ti, tj, th = self._tmp
        return (self.select, self.pair_i, self.pair_j, self.hist, self.npairs, ti, tj, th,
                self.ref_pos, self.own)

    def _walls(self) -> tuple:
        return (self.wall_p, self.wall_n, self.wall_v, self.near, self.whist)

    def _plane_velocities(self) -> None:
        """The planes' sliding velocities as they are now (a lid that changes speed sets
        its PlaneWall's velocity between fluid steps)."""
        for w, wall in enumerate(self.plane_walls):
            self.wall_v[w] = wall.velocity_of_plane

    # -- time stepping -------------------------------------------------------------------
    def advance(self, dt_fluid: float, external_force: Optional[np.ndarray] = None,
                external_torque: Optional[np.ndarray] = None,
                damping: Optional[np.ndarray] = None) -> int:
        """Advance by ``dt_fluid`` with constant external force (N, 3) and torque (N, 3)
        (2D: (N,) allowed) besides gravity; returns the number of DEM sub-steps.
        ``damping`` (N,) or (N, 3, 3): the rate C of a dashpot -C (v - v0) on each body's
        velocity, v0 its velocity now, resolved over the sub-steps (``fdfem.coupling.squeeze``);
        its impulse over this advance is left in ``damping_impulse``."""
        if dt_fluid <= 0:
            return 0
        n = max(1, int(math.ceil(dt_fluid / self.dt - 1e-9)))
        h = dt_fluid / n
        self._plane_velocities()
        self._set_external(external_force, external_torque)
        self._totals()
        damped = self._set_damping(damping, h)
        if self.comm:
            self._advance_split(n, h)
        elif self.fast:
            self._advance_fast(n, h)
        else:
            t0 = self.time
            for k in range(n):
                self.time = t0 + k * h      # prescribed bodies move with v, w at mid-sub-step
                self._step_python(h)
            self.time = t0
        if damped:
            self._close_damping(h)
        self.time += dt_fluid
        self.steps_taken += n
        return n

    def _set_damping(self, damping: Optional[np.ndarray], h: float) -> bool:
        """The dashpot's exact rate per step h, D = (m / h)(I - exp(-C h / m)) for the rate
        C (a scalar or a symmetric 3 x 3 tensor per body): the kicks then relax v - v0 by
        exp(-C h / m), stable for any C; and v0.  False: no dashpot."""
        self.damping_impulse[:] = 0.0
        if damping is None or not np.any(np.asarray(damping) != 0):
            if self.damp.any():
                self.damp[:] = 0.0
            return False
        b = self.bodies
        c = np.asarray(damping, float)
        if c.ndim == 1:
            c = c[:, None, None] * np.eye(3)
        lam, vec = np.linalg.eigh(c)                          # C = Q diag(lam) Q^T
        m = np.where(b.inv_mass > 0, 1.0 / np.maximum(b.inv_mass, 1e-300), 0.0)
        rate = -np.expm1(-lam * (h * b.inv_mass)[:, None]) * (m / h)[:, None]
        self.damp[:] = np.einsum("bij,bj,bkj->bik", vec, rate, vec)
        self.damp[b.motion != FREE] = 0.0
        self.vref[:] = b.velocity
        self.dashpot[:] = 0.0
        return True

    def _close_damping(self, h: float) -> None:
        """After a damped sub-cycle: the dashpot's impulse (the kicks gave each step's
        force for h, the last one for h / 2), and the contact force without it."""
        if self.comm:
            from mpi4py import MPI
            self.comm.Allreduce(MPI.IN_PLACE, self.dashpot)   # each body's rows from its owner
        self.damping_impulse[:] = h * (self.dashpot[0] - 0.5 * self.dashpot[1])
        self.cforce -= self.dashpot[1]
        self._totals()
        self.damp[:] = 0.0

    def _advance_fast(self, n: int, h: float) -> None:
        b = self.bodies
        done = 0
        while done < n:
            self.counts[1] = 0
            k = self._substeps(n - done, h, b.dim, self.search, self.skin, self._body_arrays(),
                               self._loads(), self._lists(), self._walls(), self.par,
                               self.counts)
            done += k
            self.num_contacts = int(self.counts[0])
            if self.counts[1] < 0:  # grow, then finish the interrupted step here
                self._grow(-int(self.counts[1]))
                self._rebuild()
                self._forces()
                self._totals()
                b.kick(0.5 * h)
                done += 1
        self.rebuilds += int(self.counts[2])
        self.counts[2] = 0

    def _advance_split(self, n: int, h: float) -> None:
        """:meth:`_advance_fast` split across ranks (:mod:`fdfem.dem.split`): the steps in
        numba up to a rebuild (:func:`~fdfem.dem.split_kernels.split_steps`: per step the
        exchange of the ghosts' states, this rank's contacts, its bodies closed and
        opened, what the others need packed); the rebuilds, when a body of any rank moved
        by half the skin, in Python; every body gathered at the end."""
        b, x = self.bodies, self.split
        self._balance()
        bodies, loads, walls = self._body_arrays(), self._loads(), self._walls()
        lists = self._lists()
        idx = np.arange(x.lo, x.hi)
        sphere, others = sphere_bodies(b.motion, b.principal, b.dim)
        sphere[:x.lo] = False
        sphere[x.hi:] = False
        others = others[(others >= x.lo) & (others < x.hi)]
        self._contact_loads[:, :x.lo] = 0.0         # others' rows: only ghost loads add up here
        self._contact_loads[:, x.hi:] = 0.0
        moved = self._open_substep(h, b.dim, self.skin, bodies, loads, lists, idx)
        self._pack_ghosts(x.send, x.sent, x.sent_offset, x.flags, b.position, b.velocity, b.omega,
                          moved)
        s = 0
        while True:
            s = self._split_steps(s, n, h, b.dim, self.skin, sphere, others, bodies, loads, lists,
                                  walls, self.par, self.counts, idx, x.arrays)
            if s == n:
                break
            # a body moved by half the skin: every rank rebuilds, then step s
            x.gather_positions(b.position)
            start = time.perf_counter()
            self._rebuild()
            x.seconds[2] += time.perf_counter() - start
            lists = self._lists()
            x.set_ghosts(self.pair_i[:self.npairs[0]], self.pair_j[:self.npairs[0]])
            self._pack_ghosts(x.send, x.sent, x.sent_offset, x.flags, b.position, b.velocity,
                              b.omega, False)
        x.gather_state(b, (self.cforce, self.ctorque))
        self.num_contacts = self._touching()

    def _balance(self) -> None:
        """Move the ranks' index ranges to equal work (:meth:`GhostExchange.balanced_bounds`)
        when a rank has 3 % more than the mean: as bodies settle the contacts gather in
        the lower slab.  A body's work is modelled (its pass, its pairs, its touching
        pairs) and scaled by the time its rank measured for its range since the last call
        (steps and rebuilds, without the waits): the model alone left one rank 10 % over
        the other.  Between sub-cycles every rank holds all bodies; the contact lists are
        gathered as for a checkpoint and each rank keeps those of its new range (the same
        pairs, order and histories: the run stays that of one rank)."""
        x = self.split
        m = int(self.npairs[0])
        i = self.pair_i[:m]
        mine = (i >= x.lo) & (i < x.hi)
        weight = PAIR_WORK + TOUCH_WORK * (self.hist[:m, 0][mine] > 0.0)
        work = BODY_WORK + np.bincount(i[mine] - x.lo, weights=weight, minlength=x.hi - x.lo)
        spent = x.seconds[1] + x.seconds[2]
        if spent > self._balanced_at:
            work *= (spent - self._balanced_at) / work.sum()
        self._balanced_at = spent
        bounds = x.balanced_bounds(work)
        if bounds is None:
            return
        contacts = self._gathered_contacts()
        m = int(contacts["npairs"][0])
        if m > self.pair_i.shape[0]:
            self._grow(m)
        self.pair_i[:m], self.pair_j[:m] = contacts["pair_i"][:m], contacts["pair_j"][:m]
        self.hist[:m] = contacts["hist"][:m]
        for name in ("near", "whist", "npairs"):
            assign_array(self, name, contacts[name])
        x.set_bounds(bounds)
        self.own = x.own
        self._keep_own_contacts()
        x.set_ghosts(self.pair_i[:self.npairs[0]], self.pair_j[:self.npairs[0]])

    def _step_python(self, h: float) -> None:
        b = self.bodies
        b.kick(0.5 * h)
        b.drift(h, self.time + 0.5 * h)
        if self.search and needs_rebuild(b.position, self.ref_pos, self.select, self.skin):
            self._rebuild()
        self._forces()
        self._totals()
        b.kick(0.5 * h)

    # -- state --------------------------------------------------------------------------
    def _state_arrays(self) -> tuple[str, ...]:
        return STATE_ARRAYS + (SHAPED_STATE_ARRAYS if len(self._shaped) else ())

    def state(self) -> dict[str, Any]:
        """What a checkpoint saves (the same on every rank): the pair list and every
        contact history, the near lists, the loads of the current step and the counters
        (contacts split across ranks: gathered, as the serial lists).  The bodies are
        saved by their own :meth:`RigidBodies.state`.  (The point-contact histories of
        shaped bodies are not part of it, as before the state protocol.)"""
        out: dict[str, Any] = {name: getattr(self, name).copy() for name in self._state_arrays()}
        out.update({name: kind(getattr(self, name)) for name, kind in STATE_SCALARS.items()})
        if self.comm:
            out.update(self._gathered_contacts())
        return out

    def _gathered_contacts(self) -> dict[str, np.ndarray]:
        """The contact lists of all ranks as one: each rank's pairs with i in its range
        (in rank order: (i, j)-sorted, the serial list) and wall contacts."""
        m, k = int(self.npairs[0]), int(self.npairs[1])
        mine = self.pair_i[:m] >= self.own[0]
        parts = self.comm.allgather((self.pair_i[:m][mine], self.pair_j[:m][mine],
                                     self.hist[:m][mine], self.near[:k]))
        pair_i, pair_j, hist, near = (np.concatenate([p[a] for p in parts]) for a in range(4))
        cap = len(pair_i) + 64
        out = {"pair_i": np.zeros(cap, np.int64), "pair_j": np.zeros(cap, np.int64),
               "hist": np.zeros((cap, HIST)), "near": np.zeros_like(self.near),
               "whist": np.zeros_like(self.whist),
               "npairs": np.array([len(pair_i), len(near)], np.int64)}
        out["pair_i"][:len(pair_i)], out["pair_j"][:len(pair_i)] = pair_i, pair_j
        out["hist"][:len(pair_i)] = hist
        out["near"][:len(near)] = near
        self.comm.Allreduce(self.whist, out["whist"])   # rows of a rank's own bodies, 0 elsewhere
        out["counts"] = self.counts.copy()
        out["counts"][0] = self.num_contacts
        return out

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Put a :meth:`state` back; the pair arrays may have grown in the saved run (then
        new arrays, with scratch arrays of the same capacity).  Contacts split across
        ranks: this rank keeps its own pairs and wall contacts."""
        for name in self._state_arrays():
            assign_array(self, name, state[name])
        for name, kind in STATE_SCALARS.items():
            setattr(self, name, kind(state[name]))
        if self.comm:
            self._keep_own_contacts()
            self.split.set_ghosts(self.pair_i[:self.npairs[0]], self.pair_j[:self.npairs[0]])
        if self._tmp[0].shape[0] != self.pair_i.shape[0]:
            cap = self.pair_i.shape[0]
            self._tmp = (np.zeros(cap, np.int64), np.zeros(cap, np.int64), np.zeros((cap, HIST)))

    def _keep_own_contacts(self) -> None:
        lo, hi = self.own
        m, k = int(self.npairs[0]), int(self.npairs[1])
        keep = np.flatnonzero(((self.pair_i[:m] >= lo) & (self.pair_i[:m] < hi))
                              | ((self.pair_j[:m] >= lo) & (self.pair_j[:m] < hi)))
        self.pair_i[:len(keep)], self.pair_j[:len(keep)] = self.pair_i[keep], self.pair_j[keep]
        self.hist[:len(keep)] = self.hist[keep]
        nw = max(len(self.plane_walls), 1)
        body = self.near[:k] // nw
        near = self.near[:k][(body >= lo) & (body < hi)]
        self.near[:len(near)] = near
        self.npairs[:] = (len(keep), len(near))
        rows = np.arange(len(self.whist)) // nw
        self.whist[(rows < lo) | (rows >= hi)] = 0.0

    # -- diagnostics ---------------------------------------------------------------------
    def kinetic_energy(self) -> float:
        return self.bodies.kinetic_energy()

    def potential_energy(self) -> float:
        """Gravitational potential -sum m g.x of the free bodies (J)."""
        b = self.bodies
        free = b.motion == FREE
        return float(-(b.mass[free] * (b.position[free] @ self.gravity)).sum())
