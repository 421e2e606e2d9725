"""The change of the pressure force on the bodies over the projection step.

In the projection scheme (``fdfem.fluid.projection``) the tentative step, where the
forcing acts, sees the pressure p^n of the step before, and p^n answered the body
velocities of the step before that: the penalty force of eq. (7) carries the pressure
force two steps late.  For a body whose drag is stiff, c dt > m (c = drag / velocity,
m the body's true mass: a bed or a row of disks whose fluid must squeeze through the
gaps), a drag lagged by two steps is unstable whatever the virtual mass M_v:
(m + M_v) z^2 - (m + 2 M_v) z + M_v + c dt = 0 has |z|^2 = (M_v + c dt) / (m + M_v)
(docs/method.md, "The two-step pressure lag").  The bodies therefore also get the change of
their pressure force
over the step,

    dF = -rho_f (G^{n+1} - G^n),   G^k = int chi^k beta^k grad(p^k) dx,

G^k the pressure force of the pressure of step k over the forcing cells of that step;
the torque likewise about each step's centre.  In the two-step lag this replaces the
pressure of the step before by this step's: a one-step lag, stable for
c dt < 2 (m + 2 M_v), as in the coupled scheme.  In a steady state, and in a steady
translation (where the pressure pattern moves with the body), dF = 0: the terminal
velocity is unchanged.  (The increment phi^{n+1} = p^{n+1} - p^n over this step's cells
alone, which looks simpler, is not zero in a translation: it lowered the settling
disk's terminal Re by 6 % at d/4, dt 0.005.)
"""
from __future__ import annotations

import typing

import numpy as np
import ufl
from dolfinx import fem

from fdfem import compat
from fdfem.ib.point_location import is_lagrange_layout

if typing.TYPE_CHECKING:  # pragma: no cover
    from fdfem.ib.forcing import ImmersedForcing

__all__ = ["PressureForceChange"]


class PressureForceChange:
    """G = int chi beta grad(p) dx and its moment over each body's forcing cells (the
    cells and owners of eq. (7) of the forcing's last update; one DG0-tested assembly
    for all bodies, compiled once), and its change since the last call."""

    def __init__(self, forcing: "ImmersedForcing", pressure: fem.Function, num_bodies: int) -> None:
        self.forcing = forcing
        g = forcing.gdim
        density = ufl.elem_mult(forcing.weight, ufl.grad(pressure)) * forcing.chi
        x = ufl.SpatialCoordinate(forcing.mesh)
        moments = [density[i] for i in range(g)] + forcing.moment(x, density)
        self.num_moments = len(moments)
        W = compat.vector_space(forcing.mesh, 0, "DG", dim=self.num_moments)
        self._form = fem.form(ufl.inner(ufl.as_vector(moments), ufl.TestFunction(W)) * ufl.dx)
        self._vec = compat.create_vector(self._form)
        self._cell_dof = compat.dg0_cell_dofs(W)
        # on the forcing cells alone (fdfem.ib.force_moments) for a P1 pressure
        self.pressure = pressure
        Q = pressure.function_space
        self._p_nodes = compat.cell_dof_layout(Q)[0]
        moments = forcing.moments
        self._direct = (moments is not None and Q.dofmap.index_map_bs == 1
                        and compat.element_family_degree(Q)[:2] == ("P", 1)
                        and is_lagrange_layout(moments.vertices, self._p_nodes,
                                               Q.tabulate_dof_coordinates(), 1))
        # G of the last call (force, torque about that step's centres); NaN: no call yet
        self.last = np.full((num_bodies, self.num_moments), np.nan)

    def current(self, centres: np.ndarray) -> np.ndarray:
        """(N, gdim + nrot): G and its moment about ``centres`` (N, 3) (collective)."""
        fz = self.forcing
        g = fz.gdim
        if self._direct:
            rows = fz.moments.pressure_rows(fz.force_cells, fz.chi_per_cell(),
                                            fz.weight.x.array.reshape(-1, fz.bs),
                                            self._p_nodes, self.pressure.x.array)
        else:
            rows = fz.force_cell_rows(self._form, self._vec, self._cell_dof, self.num_moments)
        total = fz.body_totals(rows)
        total[:, g:] = fz.about_centres(centres, total[:, :g], total[:, g:])
        return total

    def __call__(self, centres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The force (N, gdim) and torque ((N, 1) in 2D, (N, 3) in 3D) -rho_f (G^{n+1} -
        G^n) on the bodies (zero at the first call); remembers G^{n+1} (collective)."""
        g = self.forcing.gdim
        now = self.current(centres)
        change = np.where(np.isnan(self.last), 0.0, now - self.last)
        self.last = now
        out = -self.forcing.density * change
        return out[:, :g], out[:, g:]
