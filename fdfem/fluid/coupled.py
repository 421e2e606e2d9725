"""The monolithic BDF2 scheme (``time.scheme = "coupled"``): u and p of eqs (1)-(2) in one
saddle-point system per step, no splitting error."""
from __future__ import annotations

import typing

import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

from fdfem import compat
from fdfem.fluid.base import ForcingFactory, MixedUnknowns, UnsteadySolver
from fdfem.fluid.component_matrix import ComponentStepMatrix
from fdfem.fluid.linear_solvers import (SaddlePointSolver, assemble_rhs, check_converged,
                                        lu_solver)
from fdfem.fluid.quadrature import per_step_form
from fdfem.fluid.spaces import component_field
from fdfem.log import get_logger

if typing.TYPE_CHECKING:  # pragma: no cover
    from fdfem.scene.schema import Scene

__all__ = ["CoupledSolver"]

log = get_logger(__name__)

PREFIX = "fluid_coupled_"


class CoupledSolver(MixedUnknowns, UnsteadySolver):
    """Monolithic Taylor--Hood BDF2 (BDF1 first step), convection linearised with the
    extrapolated velocity u* = 2u^n - u^{n-1}:

        (a0 u + a1 u^n + a2 u^{n-1})/dt + (u* . grad) u - nu lap u + grad p = s,
        div u = 0                                                   # eqs (1)-(2)

    One mixed function ``w = (u, p)`` in W = P_k^d x P_(k-1); ``u``/``p`` are its copies
    in V and Q.  The forms are compiled and the matrices created once; every step
    re-assembles the convection part (u* changes) and solves with LU
    (``numerics.linear_solver = "mumps"``) or GMRES with a fieldsplit Schur
    preconditioner re-used across steps (``krylov``,
    :class:`fdfem.fluid.linear_solvers.SaddlePointSolver`); PETSc prefix ``fluid_coupled_``.
    The Krylov path assembles the convection on the scalar space and builds the step
    matrix without the zero cross-component blocks
    (:class:`fdfem.fluid.component_matrix.ComponentStepMatrix`), its right-hand side
    from the fixed mass matrix.
    """

    _A: PETSc.Mat                          # the step's matrix (pattern fixed, values per step)
    _A_fixed: dict[str, PETSc.Mat]         # "stokes" (nu K - B - B^T) and "mass" (M), once
    _b: PETSc.Vec
    _ksp: PETSc.KSP
    iterations: int                        # GMRES iterations so far (krylov)
    krylov: SaddlePointSolver              # the Krylov solve (krylov only)

    def __init__(self, mesh, facet_tags, groups: dict[str, int], scene: "Scene",
                 forcing: ForcingFactory | None = None) -> None:
        super().__init__(mesh, facet_tags, groups, scene, forcing)
        self._check_courant(projection=False)

    @staticmethod
    def options_prefixes(scene: "Scene") -> tuple[str, ...]:
        return (PREFIX,)

    def _compile(self) -> None:
        """The step's forms, matrices, vector and solver (once).  The matrix is split by
        what changes: the convection (and forcing) part is assembled every step, the
        Stokes part nu K - B - B^T and the velocity mass M once (Dirichlet rows and
        columns zero); A = N(u*) + (nu K - B - B^T) + (a0/dt) M."""
        (u, p), (v, q) = ufl.split(ufl.TrialFunction(self.W)), ufl.split(ufl.TestFunction(self.W))
        a0, a1, a2 = self.bdf
        dt = self.dt
        mass = ufl.inner(u, v) * ufl.dx
        stokes = (self.nu * ufl.inner(ufl.grad(u), ufl.grad(v))
                  - p * ufl.div(v) - q * ufl.div(u)) * ufl.dx
        convection, f_rhs = self._changing_terms(u, v)
        self.iterations = 0
        if self.package == "krylov":
            self._compile_krylov(stokes, mass, f_rhs)
            return
        L = -ufl.inner((a1 * self.u_n + a2 * self.u_nn) / dt, v) * ufl.dx
        if f_rhs is not None:
            L += f_rhs
        self._L = fem.form(L)
        self._b = compat.create_vector(self._L)
        self._a = fem.form((a0 / dt) * mass + convection + stokes)   # the lifting's form
        self._a_step = fem.form(convection)
        self._A = compat.create_matrix(self._a)
        self._A_fixed = {}
        for name, form in (("stokes", stokes), ("mass", mass)):
            mat = compat.create_matrix(self._a)             # A's pattern: axpy without search
            compat.assemble_matrix(mat, fem.form(form), bcs=self.bcs, diagonal=0.0)
            mat.assemble()
            self._A_fixed[name] = mat
        self._ksp = lu_solver(self.comm, self._A, PREFIX, self.package, self.options)

    def _changing_terms(self, u, v) -> tuple[ufl.Form, ufl.Form | None]:
        """The part of the step's bilinear form that changes every step, for trial u and
        test v (mixed or one component's): the convection by u* (with the outflow's
        backflow term) and the forcing's implicit part of eq. (2); and the forcing's
        right-hand side (None without a forcing)."""
        a = ufl.inner(ufl.dot(ufl.grad(u), self._advecting()), v) * ufl.dx
        backflow = self.boundaries.backflow_term(self._advecting(), u, v)
        if backflow is not None:
            a += backflow
        f_lhs, f_rhs = self._forcing_terms(u, v)          # the forcing s of eq. (2)
        if f_lhs is not None:
            a += f_lhs
        quadrature = self.scene.numerics.quadrature
        return per_step_form(a, quadrature), per_step_form(f_rhs, quadrature)

    def _compile_krylov(self, stokes: ufl.Form, mass: ufl.Form, f_rhs: ufl.Form | None) -> None:
        """The Krylov path's matrix (:class:`ComponentStepMatrix`: the per-step part
        assembled on the scalar space, one form for all components unless a forcing
        weights them differently), its GMRES solve and its right-hand side: the
        forcing's form (if any) plus -M (a1 u^n + a2 u^{n-1})/dt from the fixed mass
        matrix (the same quadrature as the LU path's form)."""
        self._L_forcing = None if f_rhs is None else fem.form(f_rhs)
        n_w = self.W.dofmap.index_map.size_local
        owned = self.spaces.v_dofs < n_w                  # V dofs whose W dof is owned
        self._history_map = (np.flatnonzero(owned), self.spaces.v_dofs[owned])
        self._history = compat.ghosted_vector(self.W)
        self._b = self._history.duplicate()     # W's layout (no right-hand-side form needed)
        dim = self.mesh.geometry.dim
        Vs = compat.scalar_space(self.mesh, self.degree)
        us, vs = ufl.TrialFunction(Vs), ufl.TestFunction(Vs)
        forms = []
        for i in range(1 if self.forcing is None else dim):
            convection, _ = self._changing_terms(component_field(us, i, dim),
                                                 component_field(vs, i, dim))
            forms.append(fem.form(convection))
        a0 = self.bdf[0]
        alpha = lambda: float(a0.value) / float(self.dt.value)  # noqa: E731
        self.components = ComponentStepMatrix(self.spaces, Vs, forms * (dim // len(forms)),
                                              stokes, mass, self.bcs, alpha)
        self._A = self.components.A
        self.krylov = SaddlePointSolver(
            self.comm, self._A, PREFIX, self.spaces.index_sets(self.comm),
            self.scene.numerics.rtol, self.options, self._schur_operators,
            alpha=alpha, nu=float(self.nu.value))
        self._ksp = self.krylov.ksp

    def _krylov_rhs(self) -> None:
        """b <- (forcing, v) - M (a1 u^n + a2 u^{n-1})/dt, no lifting (collective)."""
        a1, a2 = (float(c.value) for c in self.bdf[1:])
        dt = float(self.dt.value)
        b = self._b
        with b.localForm() as loc:
            loc.set(0.0)
        if self._L_forcing is not None:
            compat.assemble_vector(b, self._L_forcing)
            compat.ghost_update_add(b)
        v_local, w_local = self._history_map
        h = self._history
        h.array[w_local] = (-a1 / dt) * self.u_n.x.array[v_local] - (a2 / dt) * self.u_nn.x.array[v_local]
        self.components.M.multAdd(h, b, b)

    def _schur_operators(self) -> tuple[PETSc.Mat, PETSc.Mat]:
        """The pressure Laplacian L_p (p = 0 on outflows, or the pin) and mass matrix M_p
        of the Cahouet--Chabard Schur approximation, in the pressure split's numbering
        (assembled on W, the pressure block extracted; collective, once)."""
        (_, p), (_, q) = ufl.split(ufl.TrialFunction(self.W)), ufl.split(ufl.TestFunction(self.W))
        if self.boundaries.has_outflow:
            fdim = self.mesh.topology.dim - 1
            dofs = fem.locate_dofs_topological((self.W.sub(1), self.Q), fdim,
                                               self.boundaries.outflow_facets)
            p_bcs = [fem.dirichletbc(fem.Function(self.Q), dofs, self.W.sub(1))]
        else:
            p_bcs = [bc for bc in self.bcs if bc not in self.boundaries.bcs]   # the pin
        p_dofs = self.spaces.index_sets(self.comm)[1]
        out = []
        for form, bcs in ((ufl.inner(ufl.grad(p), ufl.grad(q)) * ufl.dx, p_bcs),
                          (p * q * ufl.dx, [])):
            full = compat.assemble_matrix(fem.form(form), bcs=bcs)
            full.assemble()
            out.append(full.createSubMatrix(p_dofs, p_dofs))
            full.destroy()
        return out[0], out[1]

    def _assemble_matrix(self) -> None:
        """A <- N(u*) (bc rows of the identity) + the fixed parts (collective)."""
        A = self._A
        A.zeroEntries()
        compat.assemble_matrix(A, self._a_step, bcs=self.bcs)
        A.assemble()
        same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
        A.axpy(1.0, self._A_fixed["stokes"], same)
        A.axpy(float(self.bdf[0].value) / float(self.dt.value), self._A_fixed["mass"], same)

    def step(self) -> None:
        """Advance from t to t + dt: one linear BDF2 (first step BDF1) system (collective)."""
        self._advance_levels()
        self.t += float(self.dt.value)
        with self._timed("assembly"):
            self.boundaries.update(self.t)
            if self.package == "krylov":
                self._krylov_rhs()
                self.components.assemble(self._b)      # A, lifting and bc rows of b
            else:
                self._assemble_matrix()
                assemble_rhs(self._b, self._L, self._a, self.bcs)
        with self._timed("solve"):
            self._ksp.setOperators(self._A)
            if self.package == "krylov":
                # the first BDF2 step's u* = 2u^1 - u^0 doubles an impulsive start's
                # velocity: its AMG is a poor preconditioner for later steps (110 instead
                # of 17 iterations on DFG 2D-2), so the first three steps set up their own
                self.iterations += self.krylov.solve(self._b, compat.petsc_vec(self.w),
                                                     setup=self.step_count < 3)
            else:
                self._ksp.solve(self._b, compat.petsc_vec(self.w))
            check_converged(self._ksp, "coupled step", self.t)
        self._copy_out()
        self.step_count += 1
