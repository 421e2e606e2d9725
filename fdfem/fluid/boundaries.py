"""Velocity boundary conditions of eq. (1) on the named physical groups of the mesh.

``wall`` (u = 0), ``moving_wall`` and ``inflow`` (u from expressions of x, y, z, t,
updated at every step), ``outflow`` (do-nothing: nu du/dn - p n = 0, nothing imposed on
u; with the backflow term of :meth:`BoundarySet.backflow_term` where fluid re-enters),
``slip`` (u.n = 0 on an axis-aligned boundary).  Where two groups share dofs,
prescribed velocities win over walls.  A group of the mesh without a condition is a wall
(logged).
"""
from __future__ import annotations

import typing
from dataclasses import dataclass

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI

from fdfem import compat
from fdfem.log import get_logger
from fdfem.scene.config import ConfigError
from fdfem.scene.expressions import VectorExpression, vector_expression

if typing.TYPE_CHECKING:  # pragma: no cover
    from fdfem.scene.schema import Scene

__all__ = ["BoundarySet"]

log = get_logger(__name__)


@dataclass
class _Prescribed:
    """A velocity prescribed on one group: the function holding it, its expression, and
    the nodes (blocks of V) of the group's cells with their coordinates (3, n)."""
    name: str
    value: fem.Function
    expression: VectorExpression
    nodes: np.ndarray
    points: np.ndarray


class BoundarySet:
    """Velocity Dirichlet conditions on the named boundary groups.

    ``sub`` is the velocity part of the unknown's space (``W.sub(0)`` of a mixed space)
    or None when the unknown lives in ``V`` itself.  ``bcs`` are ordered walls, slips,
    then prescribed velocities, so that prescribed values win at shared dofs.
    Collective (the outflow test and the slip normals reduce over ranks).
    """

    mesh: typing.Any
    kinds: dict[str, str]                  # group name -> condition type
    facet_tags: typing.Any                 # the mesh's facet tags (the outflow measure)
    backflow: dict[int, float]             # outflow group tag -> beta of its backflow term
    outflow_facets: np.ndarray             # local facets of all outflow groups
    has_outflow: bool                      # on any rank (then p is not defined up to a constant)
    prescribed: list[_Prescribed]
    bcs: list                              # dolfinx DirichletBCs, walls first
    time_dependent: bool
    constrained_nodes: np.ndarray          # V nodes (local) whose whole velocity is imposed
    slip_nodes: list[tuple[np.ndarray, int]]   # (V nodes, axis) with only u_axis imposed

    def __init__(self, mesh, facet_tags, groups: dict[str, int], scene: "Scene",
                 V: fem.FunctionSpace, sub: typing.Any = None) -> None:
        self.mesh = mesh
        gdim = mesh.geometry.dim
        fdim = mesh.topology.dim - 1
        for name in scene.boundaries:
            if name not in groups:
                raise ConfigError(f"boundaries.{name}: the mesh has no physical group '{name}'; "
                                  f"it has: {', '.join(sorted(groups)) or 'none'}")
        kinds = {name: scene.boundaries[name].type if name in scene.boundaries else "wall"
                 for name in groups}
        missing = sorted(set(groups) - set(scene.boundaries))
        if missing:
            log.info("boundary groups without a condition are no-slip walls: %s", ", ".join(missing))
        self.kinds = kinds
        self.facet_tags = facet_tags
        # outflow group tag -> weight beta of its backflow term
        self.backflow = {groups[n]: (scene.boundaries[n].backflow if n in scene.boundaries else 0.0)
                         for n, k in kinds.items() if k == "outflow"}
        self.outflow_facets = np.concatenate(
            [compat.facet_tag_lookup(facet_tags, groups[n]) for n, k in kinds.items()
             if k == "outflow"] or [np.zeros(0, np.int32)]).astype(np.int32)
        self.has_outflow = mesh.comm.allreduce(len(self.outflow_facets), op=MPI.SUM) > 0
        space = V if sub is None else sub
        zero = fem.Function(V)
        walls, slips, prescribed = [], [], []
        self.prescribed: list[_Prescribed] = []
        constrained: list[np.ndarray] = []
        self.slip_nodes = []
        for name in sorted(groups):
            kind = kinds[name]
            facets = compat.facet_tag_lookup(facet_tags, groups[name])
            # the nodes where the forcing of immersed bodies must not act (fdfem.ib.forcing)
            nodes = np.asarray(fem.locate_dofs_topological(V, fdim, facets), dtype=np.int32)
            if kind == "wall":
                constrained.append(nodes)
                walls.append(self._dirichlet(space, V, sub is None, facets, zero, fdim))
            elif kind == "slip":
                axis = self._normal_axis(facets, name)
                self.slip_nodes.append((nodes, axis))
                sub_i = space.sub(axis)
                V_i, _ = compat.collapse_sub(space, axis)
                dofs = fem.locate_dofs_topological((sub_i, V_i), fdim, facets)
                slips.append(fem.dirichletbc(fem.Function(V_i), dofs, sub_i))
            elif kind in ("inflow", "moving_wall"):
                constrained.append(nodes)
                expr = vector_expression(scene.boundaries[name].velocity, gdim,
                                         f"boundaries.{name}.velocity")
                value = fem.Function(V)
                cell_nodes = np.unique(compat.cell_dof_layout(V)[0][compat.facet_cells(mesh, facets)])
                points = compat.dof_coordinates(V)[cell_nodes].T.copy()
                entry = _Prescribed(name, value, expr, cell_nodes, points)
                self.prescribed.append(entry)
                self._interpolate(entry, 0.0)
                prescribed.append(self._dirichlet(space, V, sub is None, facets, value, fdim))
        self.bcs: list = walls + slips + prescribed
        self.constrained_nodes = (np.unique(np.concatenate(constrained)) if constrained
                                  else np.zeros(0, np.int32))
        self.time_dependent = any(e.expression.depends_on_time for e in self.prescribed)

    @staticmethod
    def _dirichlet(space, V, plain: bool, facets, value: fem.Function, fdim: int):
        if plain:
            return fem.dirichletbc(value, fem.locate_dofs_topological(V, fdim, facets))
        dofs = fem.locate_dofs_topological((space, V), fdim, facets)
        return fem.dirichletbc(value, dofs, space)

    def _normal_axis(self, facets, name: str) -> int:
        """The coordinate axis normal to an axis-aligned (plane) group."""
        mesh = self.mesh
        gdim = mesh.geometry.dim
        x = compat.entity_midpoints(mesh, mesh.topology.dim - 1, facets)[:, :gdim]
        # upper-case Allreduce: the pickle-based allreduce cannot take MIN/MAX of arrays
        lo, hi = np.empty(gdim), np.empty(gdim)
        mesh.comm.Allreduce(x.min(axis=0) if len(x) else np.full(gdim, np.inf), lo, op=MPI.MIN)
        mesh.comm.Allreduce(x.max(axis=0) if len(x) else np.full(gdim, -np.inf), hi, op=MPI.MAX)
        extent = hi - lo
        flat = np.flatnonzero(extent <= 1e-9 * max(float(extent.max()), 1e-300))
        if len(flat) != 1:
            raise ConfigError(f"boundaries.{name}: type 'slip' needs a plane boundary normal to "
                              "a coordinate axis")
        return int(flat[0])

    def backflow_term(self, advecting, u, v) -> ufl.Form | None:
        """beta * (1/2)(|a.n| - a.n) (u, v) on each outflow group (a the advecting velocity):
        zero where the flow leaves, a penalty on the velocity where it re-enters.

        The do-nothing condition lets the convective flux (1/2)(a.n)|u|^2 of fluid flowing
        back in through an outflow add kinetic energy without bound; with beta >= 1/2 the
        term removes at least that much (Bazilevs et al. 2009, Comput. Mech. 43:3; Braack &
        Mucha 2014, "directional do-nothing").  The immersed vortex street at Re = 1000
        blew up this way: vortices crossing the outlet at t ~ 58-67 made u.n < 0 there,
        and |u| grew at the outlet from 0.05 to 1e4 in 2.5 time units while the flow at
        the cylinder stayed at 1.8 U (docs/method.md, "The vortex street up to Re 1000").
        None without outflows or with beta = 0 everywhere."""
        terms = [(tag, beta) for tag, beta in self.backflow.items() if beta > 0]
        if not terms:
            return None
        ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=self.facet_tags)
        n = ufl.FacetNormal(self.mesh)
        an = ufl.dot(advecting, n)
        inflow = 0.5 * (abs(an) - an)                       # -(a.n)_-, >= 0
        return sum(beta * inflow * ufl.inner(u, v) * ds(tag) for tag, beta in terms)

    def _interpolate(self, entry: _Prescribed, t: float) -> None:
        """The prescribed velocity at time t on the nodes of the group's cells: the
        Lagrange interpolation, evaluated at the nodes directly (dolfinx 0.5.2's
        ``interpolate`` of a callable first fails in C++ and formats the cell array
        into the error it catches, ~1 ms a step for the cavity's lid)."""
        entry.expression.t = t
        bs = entry.value.function_space.dofmap.index_map_bs
        entry.value.x.array.reshape(-1, bs)[entry.nodes] = entry.expression(entry.points).T
        entry.value.x.scatter_forward()

    def update(self, t: float) -> None:
        """Prescribed velocities at time t (only those that depend on t)."""
        for entry in self.prescribed:
            if entry.expression.depends_on_time:
                self._interpolate(entry, t)

    def max_speed(self, times: typing.Sequence[float]) -> float:
        """Largest prescribed speed |u| at the given times (global), then back to t = 0."""
        gdim = self.mesh.geometry.dim
        speed = 0.0
        for entry in self.prescribed:
            for t in (times if entry.expression.depends_on_time else [0.0]):
                self._interpolate(entry, t)
                vals = entry.value.x.array.reshape(-1, gdim)
                if len(vals):
                    speed = max(speed, float(np.sqrt((vals**2).sum(axis=1)).max()))
            self._interpolate(entry, 0.0)
        return self.mesh.comm.allreduce(speed, op=MPI.MAX)


