"""Fictitious-domain (HFDIB) forcing: u_ib on the forced nodes, the forcing forms of
eq. (2), and the hydrodynamic force and torque of eq. (7).

Section 2.1 of the HFDIB-DEM paper.  Bodies are not in the mesh; the colour function
lambda (``fdfem.ib.colour``) marks the cells they cover, and the forcing term ``s`` of
eq. (2) drives the fluid velocity to the body velocity ``u_ib`` in the internal and
interface cells.  In the finite-element setting:

* ``u_ib`` is a function in the velocity space V.  At the dofs of internal cells it is
  the rigid velocity v + omega x r.  At the dofs of interface cells it is reconstructed
  along the body normal with the polynomial of eq. (3) through the surface velocity u_S
  and the fluid velocity at r_S + delta n and r_S + 2 delta n, falling back to eq. (4)
  and eq. (5) when the probe points are not in the fluid (walls, other bodies); the
  point-wise formulas are :mod:`fdfem.ib.reconstruction`, the probes are placed and
  evaluated here.
* The forcing is a penalised direct forcing, semi-implicit in u^{n+1}::

      s = chi gamma / dt (u_ib - u^{n+1}),   chi = ceil(lambda)   (eq. (2))

  ``lhs`` adds ``gamma/dt chi beta u.v dx`` to the implicit momentum operator and ``rhs``
  adds ``gamma/dt chi beta u_t.v dx`` to the right-hand side, where u_ib = u_t at the
  dofs reconstructed by eqs (3)/(4) and inside the body (beta = 1), while eq. (5) is
  taken implicitly, u_ib = lambda u_S + (1 - lambda) u^{n+1}, i.e. beta = lambda and
  u_t = u_S (the explicit blend with u^n needs ~1/lambda steps to act and makes the
  force of eq. (7) depend on that lag).  The paper's s replaces the momentum balance in
  the forced cells by u = u_ib; the penalty does the same up to a relative error
  ~ (nu/h^2 + |grad p|/U) dt / gamma.  gamma = ``immersed.penalty``, default 1e4:
  measured on DFG 2D-1 (docs/method.md), 1e3 leaves |u - u_ib| ~ 4 % of U inside and
  limits Cd to ~0.2 %, 1e4 gives Cd within 0.02 %, 1e5 decouples the pressure inside
  the body (delta_p on the surface goes wrong) with no gain in Cd.  The steady (Newton)
  scheme has no dt: pass ``dt=None`` and a ``time_scale`` (L/U), the rate is then
  gamma / time_scale.  The weights beta enter the matrix: solvers re-assemble it after
  every ``update`` (the fluid solver does it every step anyway).
* The hydrodynamic force is eq. (7), F = -rho_f sum_K s(K) |K|, i.e. the reaction of
  the forcing, integrated exactly over the forcing cells of each body, plus the rate of
  change of the momentum of the fluid inside the body (internal-fluid inertia), which
  is zero for fixed bodies.  Torque likewise about the body's centre.

Who scatters: ``update`` writes ``u_ib`` on every local dof of the forcing cells
(owned and ghost), adds ghost contributions to their owners and forward-scatters, so
``u_ib`` is consistent on all ranks on return.  Probe points are gathered on every
rank, located among the owned cells (``fdfem.ib.point_location``) and evaluated on the
rank that owns the containing cell (one collective per call).
"""
from __future__ import annotations

import typing

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from fdfem import compat
from fdfem.ib.body_set import BodySet, ShapeGroups, sum_by_body
from fdfem.ib.colour import AllBodyCells
from fdfem.ib.force_moments import ForceMoments
from fdfem.ib.forced_nodes import body_nodes, set_rows_in_order
from fdfem.ib.point_location import CellLocator, LagrangeProbe
from fdfem.ib.proximity import points_within
from fdfem.ib.reconstruction import (BodyState, BodyStates, angular_part, interface_velocity,
                                     rigid_velocity_at)

if typing.TYPE_CHECKING:  # pragma: no cover
    from fdfem.ib.colour import BodyCells, ColourField
    from fdfem.scene.schema import ImmersedConfig

__all__ = ["ImmersedForcing"]


_NONE = np.zeros(0, np.int64)


class ImmersedForcing:
    """The HFDIB forcing of eq. (2) for the bodies of a scene, on velocity space V."""

    mesh: typing.Any
    V: fem.FunctionSpace
    u_ib: fem.Function
    gamma: fem.Constant
    chi: fem.Function
    stats: dict[str, int]

    def __init__(self, V: fem.FunctionSpace, colour: "ColourField", config: "ImmersedConfig",
                 dt: fem.Constant | None, density: float, time_scale: float | None = None,
                 probe_spacing: float | None = None,
                 constrained_nodes: np.ndarray | None = None,
                 slip_nodes: typing.Sequence[tuple[np.ndarray, int]] = (),
                 release_zone: float = 0.0) -> None:
        self.V = V
        self.mesh = mesh = V.mesh
        self.comm: MPI.Comm = mesh.comm
        self.gdim = mesh.geometry.dim
        self.tdim = mesh.topology.dim
        self.colour = colour
        self.config = config
        self.density = float(density)
        self.order = int(config.reconstruction_order)
        self.probe_spacing = float(probe_spacing if probe_spacing is not None
                                   else getattr(config, "probe_spacing", 1.0))
        self.steady = dt is None
        if dt is None:
            if time_scale is None:
                raise ValueError("ImmersedForcing: the steady scheme (dt=None) needs time_scale")
            dt = fem.Constant(mesh, compat.ScalarType(time_scale))
        self.dt = dt
        self.gamma = fem.Constant(mesh, compat.ScalarType(config.penalty))
        self.chi = colour.indicator
        self.u_ib = fem.Function(V, name="u_ib")
        self.weight = fem.Function(V, name="forcing_weight")   # beta: 1, or lambda in eq. (5)
        self._target = fem.Function(V)         # beta * u_target
        self._count = fem.Function(V)
        self._flag = fem.Function(V)           # scratch of _cells_around
        self._nodes_kdtree = None
        self._u = fem.Function(V)              # copy of the fluid velocity for the forces

        # velocity nodes: coordinates, cell -> node map, sizes
        imap = V.dofmap.index_map
        self.num_nodes = imap.size_local + imap.num_ghosts
        self.num_nodes_owned = imap.size_local
        self.node_x = V.tabulate_dof_coordinates()[:, :self.gdim].copy()
        # the cells on boundaries with an imposed velocity are not forced (_release_boundary)
        self.bs = V.dofmap.index_map_bs
        self.cell_nodes = compat.cell_dof_layout(V)[0]
        self._cell_nodes = np.ascontiguousarray(self.cell_nodes, np.int64)
        self.released_nodes = self._cells_around(
            _NONE if constrained_nodes is None else constrained_nodes)
        self.release_zone = float(release_zone)   # the collision zone: _release_gaps
        self.released_slip = [(self._cells_around(n), int(axis)) for n, axis in slip_nodes]
        cmap = mesh.topology.index_map(self.tdim)
        self.num_cells_owned = cmap.size_local
        verts = compat.cell_vertex_coordinates(mesh)[:, :, :self.gdim]
        edges = [np.linalg.norm(verts[:, i] - verts[:, j], axis=1)
                 for i in range(verts.shape[1]) for j in range(i)]
        self.cell_size = np.max(edges, axis=0)        # longest edge h_K
        # the probes' cells, and the velocity there (dolfinx's eval if not P1/P2 on affine cells)
        self._locator = CellLocator(verts[:self.num_cells_owned])
        family, degree, _ = compat.element_family_degree(V)
        self._probe = (LagrangeProbe.build(self._locator, verts[:self.num_cells_owned],
                                           self.cell_nodes, self.node_x, degree)
                       if family == "P" else None)
        # each node's probes' cells at the last step (-1: none on this rank): tried first,
        # as the bodies move a fraction of a cell per step
        self._probe_cells = np.full((self.num_nodes, 2), -1, np.int32)
        # eq. (7) on the forcing cells alone (the forms below, assembled, if not P1/P2)
        self.moments = (ForceMoments.build(verts[:self.num_cells_owned], self.cell_nodes,
                                           self.node_x, degree) if family == "P" else None)
        self._chi_dofs = compat.dg0_cell_dofs(self.chi.function_space)

        # eq. (7): per-cell moments of s and of u, tested with DG0 (compiled once)
        x = ufl.SpatialCoordinate(mesh)
        # -s: force density on the body (per unit fluid density)
        s = self.gamma / self.dt * self.chi * (ufl.elem_mult(self.weight, self._u) - self._target)
        moments = [s[i] for i in range(self.gdim)] + self.moment(x, s)
        moments += [self._u[i] for i in range(self.gdim)] + self.moment(x, self._u)
        self.num_moments = len(moments)
        W = compat.vector_space(mesh, 0, "DG", dim=self.num_moments)
        w = ufl.TestFunction(W)
        self._moment_form = fem.form(ufl.inner(ufl.as_vector(moments), w) * ufl.dx)
        self._moment_vec = compat.create_vector(self._moment_form)
        self._cell_dof = compat.dg0_cell_dofs(W)
        self._residual_nodes = np.zeros(0, np.int32)
        # the owned forcing cells of the last update, their lambda and body (eq. (7))
        self._force_cells, self._force_lam, self._force_owner = _NONE, np.zeros(0), _NONE
        self._num_bodies = 0
        self._groups = ShapeGroups()       # the bodies' geometry groups (fdfem.ib.body_set)
        self._previous_momentum: np.ndarray | None = None
        self._layouts: dict[int, bool] = {}
        self.stats = {"eq3": 0, "eq4": 0, "eq5": 0, "inside": 0}

    def moment(self, x, f) -> list:
        """Components of x x f (about the origin): 1 in 2D, 3 in 3D."""
        if self.gdim == 2:
            return [x[0] * f[1] - x[1] * f[0]]
        return [x[1] * f[2] - x[2] * f[1], x[2] * f[0] - x[0] * f[2], x[0] * f[1] - x[1] * f[0]]

    # --- forms the fluid solver adds -------------------------------------------------
    def lhs(self, u, v) -> ufl.Form:
        """Implicit part of s (eq. (2)): gamma/dt chi (beta u).v dx."""
        return self.gamma / self.dt * self.chi * ufl.inner(ufl.elem_mult(self.weight, u), v) * ufl.dx

    def rhs(self, v) -> ufl.Form:
        """Explicit part of s (eq. (2)): gamma/dt chi (beta u_target).v dx."""
        return self.gamma / self.dt * self.chi * ufl.inner(self._target, v) * ufl.dx

    # --- per step ---------------------------------------------------------------------
    def update(self, bodies: typing.Sequence[BodyState], u_fluid: fem.Function,
               cells: typing.Sequence["BodyCells"] | None = None) -> None:
        """Rebuild u_ib for the bodies at their current poses (collective).

        ``cells`` are the lists returned by ``ColourField.update`` for the same bodies in
        the same order (the colour function must have been updated first); if omitted,
        ``colour.cells`` (the last update's lists) is used.
        """
        if cells is None:
            cells = getattr(self.colour, "cells", None)
            if cells is None:
                raise ValueError("ImmersedForcing.update needs the BodyCells of colour.update")
        if len(cells) != len(bodies):
            raise ValueError(f"{len(bodies)} bodies but {len(cells)} cell lists")
        gdim, bs = self.gdim, self.bs
        u_fluid = self._as_own(u_fluid)
        tgt = self._target.x.array.reshape(-1, bs)
        wt = self.weight.x.array.reshape(-1, bs)
        cnt = self._count.x.array.reshape(-1, bs)
        tgt[:] = 0.0
        wt[:] = 0.0
        cnt[:] = 0.0

        n = len(bodies)
        bset = self._body_set(bodies)
        velocity, omega = self._rigid_motion(bodies)
        flat = (self.colour.all_cells if cells is getattr(self.colour, "cells", None)
                else AllBodyCells.of(cells))
        internal, owner_int = flat.internal, flat.internal_owner
        interface, owner_if, lam_if = flat.interface, flat.interface_owner, flat.lam

        # body-wise cell size -> probe distance delta (one reduction for all bodies)
        h_local = np.zeros(n + 1)
        starts = np.searchsorted(owner_if, np.arange(n + 1))    # cells body by body
        some = np.flatnonzero(starts[:-1] < starts[1:])
        if len(some):
            h_local[some] = np.maximum.reduceat(self.cell_size[interface], starts[some])
        h_body = np.zeros_like(h_local)
        self.comm.Allreduce(h_local, h_body, op=MPI.MAX)
        h_body = h_body[:-1]
        self.body_cell_size = h_body     # h at each body (fdfem.coupling.squeeze)

        # the nodes of each body's internal cells, and those of its interface cells that
        # are not among them (sorted per body)
        b_int, n_int, b_if, n_if = body_nodes(internal, owner_int, interface, owner_if,
                                              self._cell_nodes, self.num_nodes, n)
        X = self.node_x[n_if]
        xb = bset.to_body(X, b_if)
        d = bset.signed_distance_body(xb, b_if)
        nrm = bset.rotate(bset.normal_body(xb, b_if), b_if)

        # inside: rigid velocity, weight 1 (per body its internal nodes, then its
        # interface nodes inside; a node of several bodies takes the last body's value)
        inside = d <= 0
        b_in = np.concatenate([b_int, b_if[inside]])
        order = np.argsort(b_in, kind="stable")
        b_in = b_in[order]
        inner = np.concatenate([n_int, n_if[inside]])[order]
        set_rows_in_order(tgt, inner, rigid_velocity_at(self.node_x[inner], bset.position[b_in],
                                                        velocity[b_in], omega[b_in]))
        wt[inner] = 1.0
        cnt[inner] = 1.0
        # the forcing cells on this rank's owned cells, for eq. (7)
        force_cells = np.concatenate([internal, interface])
        force_lam = np.concatenate([np.ones(len(internal)), lam_if])
        force_owner = np.concatenate([owner_int, owner_if])
        keep = force_cells < self.num_cells_owned
        self._force_cells, self._force_lam, self._force_owner = _one_body_per_cell(
            force_cells[keep], force_lam[keep], force_owner[keep])
        self._num_bodies = n

        # outside interface nodes: r_S, the probes r_S + delta n, r_S + 2 delta n (eqs (3), (4))
        out = ~inside
        b_out, nodes, d_out, nrm_out = b_if[out], n_if[out], d[out], nrm[out]
        r_s = X[out] - d_out[:, None] * nrm_out
        h = h_body[b_out]
        delta = self.probe_spacing * h
        need = self.order >= 1
        m = len(nodes)
        allp = (np.vstack([r_s + delta[:, None] * nrm_out, r_s + 2 * delta[:, None] * nrm_out])
                if need else np.zeros((0, gdim)))
        guess = (self._probe_cells[nodes].T.ravel() if need and self._probe is not None
                 else None)
        values, found, cells_here = self._evaluate(u_fluid, allp, guess)
        if guess is not None:
            self._probe_cells[nodes] = cells_here.reshape(2, m).T
        probe_owner = np.concatenate([b_out, b_out]) if need else _NONE
        in_fluid = found & self._outside_bodies(allp, bodies, bset, probe_owner, h_body)

        u_s = rigid_velocity_at(r_s, bset.position[b_out], velocity[b_out], omega[b_out])
        order = np.zeros(m, dtype=int)
        u_p1 = u_p2 = np.zeros((m, gdim))
        if need:
            f1, f2 = in_fluid[:m], in_fluid[m:]
            u_p1, u_p2 = values[:m], values[m:]
            order[f1] = 1
            if self.order == 2:
                order[f1 & f2] = 2
        lam = np.clip(0.5 - d_out / np.maximum(h, 1e-300), 0.0, 1.0)   # planar-interface fraction
        # eqs (3), (4): u_ib prescribed (weight 1); eq. (5) taken implicitly,
        # u_ib = lam u_S + (1 - lam) u^{n+1}: weight lam, target lam u_S
        beta = np.where(order > 0, 1.0, lam)
        zero_c = np.zeros((m, gdim))
        u_t = interface_velocity(d_out, u_s, u_p1, u_p2, zero_c, lam, delta, order)
        set_rows_in_order(tgt, nodes, u_t)
        set_rows_in_order(wt, nodes, np.repeat(beta[:, None], bs, axis=1))
        cnt[nodes] = 1.0
        counts = np.bincount(order, minlength=3)
        self.stats = {"eq3": int(counts[2]), "eq4": int(counts[1]), "eq5": int(counts[0]),
                      "inside": len(inner)}
        self._residual_nodes = inner

        # ghosts -> owners (average of the ranks that computed a node), then forward
        for f in (self._target, self.weight, self._count):
            compat.ghost_update_add(compat.petsc_vec(f))
        nown = self.num_nodes_owned
        c = np.maximum(cnt[:nown], 1.0)
        tgt[:nown] /= c
        wt[:nown] /= c
        self._release_boundary(tgt, wt)
        self._release_gaps(bset, h_body, tgt, wt)
        for f in (self._target, self.weight):
            compat.ghost_update_forward(compat.petsc_vec(f))
        # the reported u_ib (eq. (5) with the current fluid velocity where blended)
        u_ib = self.u_ib.x.array
        np.subtract(1.0, self.weight.x.array, out=u_ib)
        u_ib *= u_fluid.x.array
        u_ib += self._target.x.array

    def _cells_around(self, nodes: np.ndarray) -> np.ndarray:
        """Owned nodes of the cells that have a node in ``nodes`` (local node numbers on
        this rank; collective).  Flags are summed onto owners and sent back twice, so
        that the answer does not depend on the partition."""
        flag = self._flag
        arr = flag.x.array.reshape(-1, self.bs)
        for step in range(2):
            hit = np.zeros(len(arr), bool)
            if step == 0:
                hit[np.asarray(nodes, np.int64)] = True
            else:
                hit[np.unique(self.cell_nodes[(arr[self.cell_nodes, 0] > 0).any(axis=1)])] = True
            arr[:] = 0.0
            arr[hit] = 1.0
            compat.ghost_update_add(compat.petsc_vec(flag))
            compat.ghost_update_forward(compat.petsc_vec(flag))
        released = np.flatnonzero(arr[:self.num_nodes_owned, 0] > 0).astype(np.int32)
        arr[:] = 0.0
        return released

    def _release_boundary(self, target: np.ndarray, weight: np.ndarray) -> None:
        """No forcing in the cells on a boundary that imposes the velocity (walls, lids,
        inflows; on slip boundaries the normal component): weight and target zero on
        their owned nodes (the caller forward-scatters).  A body within a cell of a
        wall asks the fluid of those cells to follow it, while the wall's nodes keep the
        wall's velocity: the gap flow cannot be represented on the mesh, continuity and
        no-slip make u = u_ib infeasible there, and the reaction of eq. (7) grows like
        gamma: in tests/test_wall_impact.py a disk 0.6 h above the floor got a force of
        4.4e3 against its weight of 24 and was thrown out of the box (releasing the
        wall's nodes alone still gave 873).  A resolved gap is wider than a cell; below
        that the DEM contact takes over, and the lost forcing of one cell row next to a
        wall is the price.""" 
        target[self.released_nodes] = 0.0
        weight[self.released_nodes] = 0.0
        for nodes, axis in self.released_slip:
            if axis < self.bs:
                target[nodes, axis] = 0.0
                weight[nodes, axis] = 0.0

    def _release_gaps(self, bset: BodySet, h_body: np.ndarray,
                      target: np.ndarray, weight: np.ndarray) -> None:
        """No forcing in the cells between two bodies closer than about two cells: the
        nodes within one interface cell size h of both surfaces (with a collision zone z,
        ``release_zone``: within max(h, z/2 + h/4)), and every cell that has one of them
        (owned nodes; the caller forward-scatters).  The gap flow is not
        resolved there, and the two bodies' forcings ask the same nodes for different
        velocities (the last body won): a disk falling onto a fixed one was thrown off
        with a force of 1.8e3 against its weight of 24 at a gap of 0.75 h
        (tests/test_wall_impact.py).  As at a wall, the DEM contact takes over.  The
        nodes are found from the geometry (the same on every rank); collective when some
        pair of bodies is that close (the body states are the same on every rank)."""
        n = len(h_body)
        if n < 2:
            return
        centres = bset.position[:, :self.gdim]
        # two disks resting on each other at a zone of 2 h have their mid-gap nodes at h
        # from both: with the band h they sat at the threshold, and the resting pair of
        # demos/disks-cavity.toml, quiet with the squeeze damping, was kicked apart within
        # 3 steps by its gap's flow (|F_h| 2000 N/m = 7000 W at t 1.904 s; with the band
        # z/2 + h/4 = 1.25 h quiet: docs/method.md, "The cure: a squeeze dashpot").  Without a zone the band stays
        # h (at 1.25 h the coarse DKT pair of tests/test_dkt.py did not tumble)
        band = np.maximum(h_body, 0.5 * self.release_zone + 0.25 * h_body)
        reach = bset.attribute("bounding_radius") + band
        dist = np.linalg.norm(centres[:, None] - centres[None], axis=2)
        pairs = np.argwhere(np.triu(dist < reach[:, None] + reach[None], 1))
        if not len(pairs):
            return
        # the nodes near each body of a pair (all bodies at once), then those near both
        # bodies of some pair: the union over the pairs of near[a] & near[b]
        involved = np.unique(pairs)
        lists = self._node_tree().query_ball_point(centres[involved], reach[involved])
        owner = np.repeat(involved, [len(x) for x in lists])
        close = np.concatenate([np.asarray(x, np.int64) for x in lists] + [_NONE])
        keep = bset.signed_distance(self.node_x[close], owner) < band[owner]
        close, owner = close[keep], owner[keep]
        order = np.lexsort((owner, close))           # by node, then body
        close, owner = close[order], owner[order]
        pair_keys = pairs[:, 0] * n + pairs[:, 1]    # a < b
        contested = []
        for shift in range(1, n):                    # node entries shift apart: bodies a < b
            same = close[shift:] == close[:-shift]
            if not same.any():
                break
            hit = same & np.isin(owner[:-shift] * n + owner[shift:], pair_keys)
            contested.append(close[shift:][hit])
        contested = np.concatenate(contested + [_NONE])
        if not self.comm.allreduce(len(contested) > 0, op=MPI.LOR):
            return                                   # no node near two bodies: nothing to release
        released = self._cells_around(contested)
        target[released] = 0.0
        weight[released] = 0.0

    def _node_tree(self):
        """A k-d tree of the local velocity nodes (built on first use: only scenes with
        bodies close to each other need it)."""
        if self._nodes_kdtree is None:
            from scipy.spatial import cKDTree
            self._nodes_kdtree = cKDTree(self.node_x)
        return self._nodes_kdtree

    def _as_own(self, u: fem.Function) -> fem.Function:
        """``u`` itself if its dofs are numbered like V's, else its interpolant in V."""
        space = u.function_space
        if space is self.V:
            return u
        key = id(space)
        if key not in self._layouts:
            x = space.tabulate_dof_coordinates()
            same = (x.shape == self.V.tabulate_dof_coordinates().shape
                    and space.dofmap.index_map_bs == self.bs
                    and np.allclose(x[:, :self.gdim], self.node_x))
            self._layouts[key] = bool(self.comm.allreduce(same, op=MPI.LAND))
        if self._layouts[key]:
            return u
        self._u.interpolate(u)
        return self._u

    def _evaluate(self, u: fem.Function, points: np.ndarray, guess: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u at points given by this rank, wherever they are (collective): (values, found,
        the owned cell of each point on this rank or -1).  Each rank first reads its own
        points in its owned cells (trying the cells ``guess`` first); only the points none
        of them holds (next to the partition boundary: a few per cent) are gathered and
        read by every rank, their values summed over ranks (a point on a shared face,
        found by two ranks, gets the mean of equal values)."""
        comm, gdim = self.comm, self.gdim
        values, cells = self._local_values(u, points, guess)
        found = cells >= 0
        if comm.size == 1:
            return values, found, cells
        lost = np.flatnonzero(~found)
        counts = comm.allgather(len(lost))
        if not sum(counts):
            return values, found, cells
        offset = int(sum(counts[:comm.rank]))
        pts = np.zeros((int(sum(counts)), gdim))
        comm.Allgatherv(np.ascontiguousarray(points[lost], float).ravel(),
                        [pts.ravel(), np.array(counts) * gdim])
        there, cells_there = self._local_values(u, pts)
        vals = np.column_stack([there, (cells_there >= 0).astype(float)])
        summed = np.zeros_like(vals)
        comm.Allreduce(vals, summed, op=MPI.SUM)
        mine = summed[offset:offset + len(lost)]
        n = mine[:, gdim]
        values[lost] = mine[:, :gdim] / np.maximum(n, 1.0)[:, None]
        found[lost] = n > 0
        return values, found, cells

    def _local_values(self, u: fem.Function, points: np.ndarray, guess: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
        """u at the points (n, gdim) that an owned cell of this rank holds (0 elsewhere),
        and that cell (-1: none); ``guess``: a cell to try first for each point."""
        if self._probe is not None:
            values, cells = self._probe.locate_values(u.x.array.reshape(-1, self.bs), points,
                                                      guess)
            return values[:, :self.gdim], cells
        values = np.zeros((len(points), self.gdim))
        cells = self._locator.locate(points)
        hit = np.flatnonzero(cells >= 0)
        if len(hit):
            p3 = np.zeros((len(hit), 3))
            p3[:, :self.gdim] = points[hit]
            values[hit] = compat.evaluate(u, p3, cells[hit])[:, :self.gdim]
        return values, cells

    def _outside_bodies(self, points: np.ndarray, bodies: typing.Sequence[BodyState],
                        bset: BodySet | None = None, probe_owner: np.ndarray | None = None,
                        h_body: np.ndarray | None = None) -> np.ndarray:
        """True where a point is outside every body (in the fluid as far as bodies go):
        the points within each body's bounding radius of its centre
        (``fdfem.ib.proximity``), tested with its signed distance.  Given the body each
        probe belongs to (``probe_owner``) and the bodies' cell sizes (``h_body``), a
        probe closer than h_b to another body b is not fluid either: it would read b's
        u_ib, which was
        reconstructed from probes in this body's band, an explicit loop between the two
        reconstructions of a gap narrower than two cells (demos/dkt-2d.toml: equal and
        opposite forces on the two disks changing sign every step, then a kick of 175
        dyn/cm); such nodes fall back to eq. (4) or eq. (5)."""
        ok = np.ones(len(points), dtype=bool)
        if not len(points) or not len(bodies):
            return ok
        bset = bset if bset is not None else self._body_set(bodies)
        margin = (np.zeros(len(bodies)) if h_body is None or probe_owner is None
                  else np.asarray(h_body, float))
        radius = bset.attribute("bounding_radius") + margin
        centres = bset.position[:, :self.gdim]
        near, owner = points_within(points, centres, radius)    # |x - c| <= radius
        limit = np.zeros(len(near))
        if probe_owner is not None and len(probe_owner):
            other = probe_owner[near] != owner
            if bset.all_round:
                # a disk's or sphere's own probes lie k delta outside it (k = 1, 2): only
                # the other bodies can hold them
                near, owner = near[other], owner[other]
                limit = margin[owner]
            else:
                limit[other] = margin[owner[other]]
        ok[near[bset.signed_distance(points[near], owner) <= limit]] = False
        return ok

    def _body_set(self, bodies: typing.Sequence[BodyState]) -> BodySet:
        """The bodies' poses as arrays, their shapes grouped by geometry."""
        return BodySet.from_poses([(b.shape, b.pose) for b in bodies], self._groups, bodies)

    def _rigid_motion(self, bodies: typing.Sequence[BodyState]) -> tuple[np.ndarray, np.ndarray]:
        """Velocities (N, gdim) and angular velocities ((N,) in 2D, (N, 3) in 3D)."""
        g = self.gdim
        if isinstance(bodies, BodyStates):
            return bodies.velocity[:, :g], bodies.omega
        try:      # the common case in one array each: equal lengths, scalar omega in 2D
            velocity = np.array([b.velocity for b in bodies], float).reshape(len(bodies), -1)[:, :g]
            omega = np.array([b.angular_velocity for b in bodies], float)
            if (omega.ndim == 1 and g == 2) or (omega.shape[1:] == (3,) and g == 3):
                return velocity, omega
        except ValueError:
            velocity = np.array([np.asarray(b.velocity, float)[:g] for b in bodies]).reshape(-1, g)
        omega = np.array([angular_part(b.angular_velocity, g) for b in bodies])
        return velocity, omega.reshape(-1) if g == 2 else omega.reshape(-1, 3)

    # --- diagnostics and forces -----------------------------------------------------------
    def residual(self, u_fluid: fem.Function) -> float:
        """max |u - u_ib| over the velocity dofs inside the bodies (all ranks)."""
        bs = self.bs
        u_fluid = self._as_own(u_fluid)
        nodes = self._residual_nodes[self._residual_nodes < self.num_nodes_owned]
        err = 0.0
        if len(nodes):
            diff = (u_fluid.x.array.reshape(-1, bs)[nodes] - self.u_ib.x.array.reshape(-1, bs)[nodes])
            err = float(np.max(np.linalg.norm(diff, axis=1)))
        return self.comm.allreduce(err, op=MPI.MAX)

    def hydrodynamic_forces(self, u_fluid: fem.Function, bodies: typing.Sequence[BodyState] | None = None,
                            internal_inertia: bool | np.ndarray = True) -> list[tuple[np.ndarray, np.ndarray]]:
        """(F, T) of each body: :meth:`hydrodynamic_force_arrays` body by body."""
        return list(zip(*self.hydrodynamic_force_arrays(u_fluid, bodies, internal_inertia)))

    def hydrodynamic_force_arrays(self, u_fluid: fem.Function,
                                  bodies: typing.Sequence[BodyState] | None = None,
                                  internal_inertia: bool | np.ndarray = True
                                  ) -> tuple[np.ndarray, np.ndarray]:
        """F (N, gdim) and T ((N, 1) in 2D, (N, 3) in 3D) on the bodies of the last
        update: eq. (7) plus internal-fluid inertia.

        F = rho_f sum_K gamma/dt (u - u_ib)|_K  (= -rho_f sum s |K|) + d/dt rho_f int lambda u,
        T likewise with (x - c) x, about the centre c of each body (``bodies``; the origin
        if not given).  Reduced over ranks; 2D torque is a scalar in a 1-vector.
        ``internal_inertia=False`` (or False for some bodies, a boolean per body) leaves out
        the d/dt term (the driver then treats the fluid inside a free body as moving rigidly
        with it, implicitly: fdfem.coupling).
        """
        u_fluid = self._as_own(u_fluid)
        if u_fluid is not self._u:
            self._u.x.array[:] = u_fluid.x.array
        g = self.gdim
        nrot = 1 if g == 2 else 3
        if self.moments is not None:
            bs = self.bs
            rows = self.moments.penalty_rows(
                self._force_cells, self.chi_per_cell(), self.weight.x.array.reshape(-1, bs),
                self._target.x.array.reshape(-1, bs), self._u.x.array.reshape(-1, bs),
                float(self.gamma.value) / float(self.dt.value))
        else:
            rows = self.force_cell_rows(self._moment_form, self._moment_vec, self._cell_dof,
                                        self.num_moments)
        rows[:, g + nrot:] *= self._force_lam[:, None]        # lambda u: the internal momentum
        total = self.body_totals(rows)
        rho = self.density
        momentum = rho * total[:, g + nrot:]
        dmom = np.zeros_like(momentum)
        if (not self.steady and self._previous_momentum is not None
                and self._previous_momentum.shape == momentum.shape):
            keep = np.broadcast_to(np.asarray(internal_inertia, dtype=bool), (len(momentum),))
            dmom = keep[:, None] * (momentum - self._previous_momentum) / float(self.dt.value)
        self._previous_momentum = momentum
        F = rho * total[:, :g] + dmom[:, :g]
        T = rho * total[:, g:g + nrot] + dmom[:, g:]
        if bodies is not None:                 # about each body's centre
            centres = np.zeros((len(bodies), 3))
            centres[:, :g] = (bodies.position[:, :g] if isinstance(bodies, BodyStates) else
                              np.array([b.centre[:g] for b in bodies]).reshape(len(bodies), g))
            T = self.about_centres(centres, F, T)
        return F, T

    @property
    def force_cells(self) -> np.ndarray:
        """The owned forcing cells of the last update (eq. (7)), each of one body."""
        return self._force_cells

    def chi_per_cell(self) -> np.ndarray:
        """chi = ceil(lambda) (eq. (2)) of every local cell, by cell index."""
        return self.chi.x.array[self._chi_dofs]

    def force_cell_rows(self, form: fem.Form, vec, cell_dof: np.ndarray, width: int) -> np.ndarray:
        """Assemble ``form``, tested with a DG0 space of ``width`` components, into ``vec``
        and return its rows on the owned forcing cells of the last update (one row of
        ``width`` moments per cell; no scatter: the cells are owned)."""
        with vec.localForm() as loc:
            loc.set(0.0)
        compat.assemble_vector(vec, form)
        return vec.array.reshape(-1, width)[cell_dof[self._force_cells]]

    def body_totals(self, rows: np.ndarray) -> np.ndarray:
        """(N, k): the rows of :meth:`force_cell_rows` summed per body, over every rank."""
        local = sum_by_body(self._force_owner, rows, self._num_bodies)
        total = np.zeros_like(local)
        self.comm.Allreduce(local, total, op=MPI.SUM)
        return total

    def about_centres(self, centres: np.ndarray, force: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """The torques about the origin, ``torque`` (N, 1 in 2D / 3 in 3D), moved to the
        bodies' ``centres`` (N, 3): T - c x F."""
        g = self.gdim
        f3 = np.zeros((len(force), 3))
        f3[:, :g] = force
        shift = np.cross(np.asarray(centres, float).reshape(-1, 3), f3)
        return torque - (shift[:, 2:] if g == 2 else shift)

    def reset_inertia(self) -> None:
        """Forget the internal-fluid momentum history (steady solves, restarts)."""
        self._previous_momentum = None

    # --- checkpoint state (the Stateful protocol of fdfem.io.checkpoint) -----------------
    def state(self) -> dict[str, typing.Any]:
        """What a restart needs: the forcing's Functions (chi is the colour field's
        indicator, eq. (2); the checkpoint saves them cell by cell) and, once forces
        have been evaluated, the internal-fluid momentum rho_f int lambda u of each body
        (the d/dt term of ``hydrodynamic_forces``, eq. (7)), the same on every rank.
        Everything else is rebuilt from the mesh or by the next ``update``."""
        out: dict[str, typing.Any] = {"chi": self.chi, "u_ib": self.u_ib, "weight": self.weight,
                                      "target": self._target, "count": self._count,
                                      "u_fluid": self._u}
        if self._previous_momentum is not None:
            out["previous_momentum"] = self._previous_momentum.copy()
        return out

    def load_state(self, state: typing.Mapping[str, typing.Any]) -> None:
        """Take the non-Function part of :meth:`state` (the Functions were written back
        into this object's Functions by the checkpoint); no saved momentum: no history."""
        momentum = state.get("previous_momentum")
        self._previous_momentum = None if momentum is None else np.array(momentum, dtype=float)


def _one_body_per_cell(cells: np.ndarray, lam: np.ndarray,
                       owner: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The forcing cells for eq. (7) with a cell forced by two bodies (a gap below a
    cell) counted for one of them only: the one with the larger lambda there (the
    lower body number on ties).  Counted for both, each body also got the reaction of
    the other's forcing in that cell.  Owned cells only: the decision is the owner's."""
    if len(np.unique(cells)) == len(cells):
        return cells, lam, owner
    order = np.lexsort((owner, -lam, cells))           # by cell, largest lambda first
    first = np.ones(len(order), bool)
    first[1:] = cells[order[1:]] != cells[order[:-1]]
    pick = np.sort(order[first])
    return cells[pick], lam[pick], owner[pick]
