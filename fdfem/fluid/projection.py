"""The projection scheme (``time.scheme = "projection"``): incremental pressure correction
of eqs (1)-(2), Krylov solves only, so that the cost per step is about linear in the
number of dofs (3D)."""
from __future__ import annotations

import typing

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from fdfem import compat
from fdfem.fluid.base import ForcingFactory, UnsteadySolver
from fdfem.fluid.boundaries import BoundarySet
from fdfem.fluid.linear_solvers import assemble_rhs, krylov_solver, lu_solver
from fdfem.fluid.quadrature import per_step_form
from fdfem.fluid.spaces import component_field
from fdfem.log import get_logger

if typing.TYPE_CHECKING:  # pragma: no cover
    from fdfem.scene.schema import Scene

__all__ = ["ProjectionSolver"]

log = get_logger(__name__)

MOMENTUM, PRESSURE, CORRECTION, PRESSURE_UPDATE = (
    "fluid_momentum_", "fluid_pressure_", "fluid_correction_", "fluid_pressure_update_")


# Steps over which step 1's ILU is kept while its matrix changes (only the convection by
# u* does); sooner if the iterations grow (_ComponentSystem.keep_preconditioner).
PRECONDITIONER_AGE = 10


class _ComponentSystem:
    """One scalar system of steps 1 or 3: its form, matrix and KSP (shared by the
    velocity components whose operator and Dirichlet dofs are the same).  ``age``: the
    steps its preconditioner has been kept over while the matrix changed; ``fresh``: the
    iterations of the solves just after it was last computed; ``last``: those of the
    step before."""

    def __init__(self, form: fem.Form, A: PETSc.Mat, ksp: PETSc.KSP,
                 shared_csr: compat.SharedCSRMatrix | None = None) -> None:
        self.form, self.A, self.ksp = form, A, ksp
        self.shared_csr = shared_csr
        self.age, self.fresh, self.last = 0, 0, 0
        self.coefficients: tuple[float, ...] = ()

    def assemble(self) -> None:
        """The matrix of the form without conditions (values zeroed first)."""
        if self.shared_csr is not None:
            self.shared_csr.assemble()
            return
        self.A.zeroEntries()
        compat.assemble_matrix(self.A, self.form)
        self.A.assemble()

    def keep_preconditioner(self, max_age: int, coefficients: tuple[float, ...]) -> bool:
        """Keep the preconditioner of the steps before for this step's matrix (True) unless
        it is ``max_age`` steps old, the last step needed more than one iteration over the
        iterations of its first one, or the matrix's ``coefficients`` (a0/dt: BDF1 to
        BDF2 after the first step) changed; a refresh is counted here."""
        keep = (0 < self.age < max_age and self.last <= self.fresh + 1
                and coefficients == self.coefficients)
        self.age = self.age + 1 if keep else 1
        self.coefficients = coefficients
        self.ksp.getPC().setReusePreconditioner(keep)
        return keep


class ProjectionSolver(UnsteadySolver):
    """Incremental pressure correction (IPCS) with BDF2 and extrapolated convection.

    Per step (a0, a1, a2 the BDF coefficients, u* = 2u^n - u^{n-1}):

    1. tentative velocity  (a0 u~ + a1 u^n + a2 u^{n-1})/dt + (u*.grad) u~ - nu lap u~
       = -grad p^n + s, velocity BCs                        (prefix ``fluid_momentum_``)
    2. pressure increment  (grad phi, grad q) = -(a0/dt)(div u~, q), phi = 0 on outflows
                                                            (prefix ``fluid_pressure_``)
    3. velocity correction (u, v) = (u~, v) - (dt/a0)(grad phi, v)
                                                            (prefix ``fluid_correction_``)
    4. pressure update     standard: p = p^n + phi;  rotational: (p, q) = (p^n + phi
       - nu div u~, q)                                      (prefix ``fluid_pressure_update_``)

    Steps 1 and 3 do not couple the velocity components (mass, gradient-form viscosity,
    convection by u*, the forcing's elementwise beta u and SUPG act on each component
    alone), so they are solved component by component on the scalar space ``Vs`` (as
    oasis does): the scalar matrix has 1/d^2 of the entries of the vector one (whose
    off-diagonal blocks are zeros in the pattern), which makes assembly d^2 and the
    solves about d times cheaper.  Components with the same operator and Dirichlet dofs
    (no forcing, no slip wall) share one matrix and one KSP.  The momentum matrix is
    re-assembled every step (u* changes); the Poisson and mass matrices are assembled
    once, and the Poisson matrix (with an outflow) is factorised once.  With
    ``numerics.supg`` step 1 gets a consistent streamline-upwind term (``_supg_terms``).
    """

    u_tent: fem.Function                   # tentative velocity u~ of step 1
    u_star: fem.Function                   # u* = e1 u^n + e2 u^(n-1), convecting in step 1
    phi: fem.Function                      # pressure increment of step 2
    pressure_bcs: list                     # phi = 0 on outflows
    rotational: bool
    preconditioner_age: int                # steps a momentum preconditioner is kept (1: never)
    iterations: dict[str, int]             # Krylov iterations so far, by sub-solve (all components)
    Vs: fem.FunctionSpace                  # the scalar space of one velocity component

    def __init__(self, mesh, facet_tags, groups: dict[str, int], scene: "Scene",
                 forcing: ForcingFactory | None = None) -> None:
        super().__init__(mesh, scene)
        self.V = compat.vector_space(mesh, self.degree)
        self.Q = compat.scalar_space(mesh, self.degree - 1)
        self.u = fem.Function(self.V, name="velocity")
        self.p = fem.Function(self.Q, name="pressure")
        self._make_levels()
        self.u_tent = fem.Function(self.V)
        self.u_star = fem.Function(self.V)      # the extrapolated velocity of step 1
        self.phi = fem.Function(self.Q)
        self._set_initial_velocity()
        self.boundaries = BoundarySet(mesh, facet_tags, groups, scene, self.V)
        self.bcs = self.boundaries.bcs
        fdim = mesh.topology.dim - 1
        self.pressure_bcs = []
        if self.boundaries.has_outflow:
            dofs = fem.locate_dofs_topological(self.Q, fdim, self.boundaries.outflow_facets)
            self.pressure_bcs = [fem.dirichletbc(PETSc.ScalarType(0.0), dofs, self.Q)]
        self.rotational = scene.numerics.projection == "rotational"
        # [frame]: the mesh translates with velocity V (fdfem.coupling.frame sets it before
        # each step); the convecting velocity is then u* - V.  None (nothing compiled in)
        # without a frame
        self.frame_velocity = (fem.Constant(mesh, np.zeros(mesh.geometry.dim, PETSc.ScalarType))
                               if scene.frame.follow else None)
        self.num_dofs = (self.V.dofmap.index_map.size_global * self.V.dofmap.index_map_bs
                         + self.Q.dofmap.index_map.size_global)
        self._attach_forcing(forcing)
        # never with a forcing, whose gamma/dt rows move with the bodies: a kept ILU there
        # took 8x the iterations (the settling disk), and its preconditioned residual norm
        # gave positions 3e-4 apart
        self.preconditioner_age = PRECONDITIONER_AGE if self.forcing is None else 1
        self._split_components()
        self._compile()
        self._extrapolate()
        self._check_courant(projection=True)
        self.iterations = {"momentum": 0, "pressure": 0, "correction": 0}

    def _split_components(self) -> None:
        """The scalar space Vs, each component's dofs in V, and the Dirichlet conditions
        of each component on Vs (values copied from ``self.bcs`` by ``_update_component_bcs``)."""
        dim = self.mesh.geometry.dim
        self.Vs = compat.scalar_space(self.mesh, self.degree)
        self._maps = [compat.sub_space_map(self.V, i, self.Vs) for i in range(dim)]
        n_v = len(self.u.x.array)
        component = np.empty(n_v, dtype=np.int32)
        node = np.empty(n_v, dtype=np.int32)
        for i, m in enumerate(self._maps):
            component[m] = i
            node[m] = np.arange(len(m), dtype=np.int32)
        dofs = [bc.dof_indices()[0] for bc in self.bcs]
        dofs = np.unique(np.concatenate(dofs)) if dofs else np.zeros(0, np.int32)
        self._bc_values = fem.Function(self.V)         # g on the Dirichlet dofs of V
        self._component_values = [fem.Function(self.Vs) for _ in range(dim)]
        self._component_dofs = [np.sort(node[dofs[component[dofs] == i]]) for i in range(dim)]
        self._component_bcs = [[fem.dirichletbc(g, d)] for g, d in
                               zip(self._component_values, self._component_dofs)]
        same = all(np.array_equal(d, self._component_dofs[0]) for d in self._component_dofs)
        self._same_dofs = bool(self.comm.allreduce(int(same), op=MPI.MIN))
        imap = self.Vs.dofmap.index_map
        self._bc_rows = [(d[d < imap.size_local] + imap.local_range[0]).astype(PETSc.IntType)
                         for d in self._component_dofs]     # owned, global
        self._update_component_bcs()

    def _update_component_bcs(self) -> None:
        """Component i of the Dirichlet values of ``self.bcs`` (ghosts included)."""
        g = compat.petsc_vec(self._bc_values)
        compat.set_bc(g, self.bcs)
        compat.ghost_update_forward(g)
        for value, m in zip(self._component_values, self._maps):
            value.x.array[:] = self._bc_values.x.array[m]

    def _momentum_forms(self, u, v) -> tuple[ufl.Form, ufl.Form | None]:
        """Step 1 for trial u and test v (vector-valued): the bilinear form, and the part of
        the right-hand side that is not a product of the fixed matrices of ``_compile``
        (the forcing's and SUPG's, or None).  The rest, -(a1 u^n + a2 u^{n-1})/dt . v
        + p^n div v, is M w + B p (``_momentum_rhs``)."""
        a0 = self.bdf[0]
        dt, nu = self.dt, self.nu
        # the momentum eq. (1) with p^n, forcing s of eq. (2)
        a = ((a0 / dt) * ufl.inner(u, v) + ufl.inner(ufl.dot(ufl.grad(u), self._advecting()), v)
             + nu * ufl.inner(ufl.grad(u), ufl.grad(v))) * ufl.dx
        backflow = self.boundaries.backflow_term(self._advecting(), u, v)
        if backflow is not None:
            a += backflow
        L = None
        f_lhs, f_rhs = self._forcing_terms(u, v)          # the forcing s of eq. (2)
        if f_lhs is not None:
            a += f_lhs
            L = f_rhs
        if self.scene.numerics.supg:
            a_s, L_s = self._supg_terms(u, v)
            a += a_s
            L = L_s if L is None else L + L_s
        quadrature = self.scene.numerics.quadrature
        return per_step_form(a, quadrature), per_step_form(L, quadrature)

    def _advecting(self) -> ufl.core.expr.Expr:
        """u* - V: the velocity relative to the mesh, which moves with V (the frame's).
        u* = e1 u^n + e2 u^(n-1) is one function, summed at the nodes each step
        (``_extrapolate``): the step's kernels then evaluate and pack one coefficient,
        not two."""
        return self.u_star if self.frame_velocity is None else self.u_star - self.frame_velocity

    def _extrapolate(self) -> None:
        """u* <- e1 u^n + e2 u^(n-1) at every node (ghosts included: the levels are)."""
        e1, e2 = (float(c.value) for c in self.extrapolation)
        np.add(e1 * self.u_n.x.array, e2 * self.u_nn.x.array, out=self.u_star.x.array)

    def _component_systems(self, bilinear: typing.Callable, prefix: str, ksp_type: str,
                           pc_type: str, shared: bool, direct: str | None = None,
                           per_step: bool = False) -> list[_ComponentSystem]:
        """One scalar system per component, or one for all when ``shared``; a Krylov
        solve, or with ``direct`` (a factor package) LU factorised at the first solve.
        ``per_step``: a matrix assembled every step, on one rank into dolfinx's CSR
        arrays that the PETSc matrix shares (``compat.SharedCSRMatrix``)."""
        dim = self.mesh.geometry.dim
        us, vs = ufl.TrialFunction(self.Vs), ufl.TestFunction(self.Vs)
        systems = []
        for i in range(1 if shared else dim):
            form = fem.form(bilinear(component_field(us, i, dim), component_field(vs, i, dim)))
            shared_csr = (compat.SharedCSRMatrix(form) if per_step and self.comm.size == 1
                          else None)
            A = compat.create_matrix(form) if shared_csr is None else shared_csr.A
            ksp = (lu_solver(self.comm, A, prefix, direct, self.options) if direct else
                   krylov_solver(self.comm, A, prefix, ksp_type, pc_type, self.scene.numerics.rtol,
                                 self.options))
            systems.append(_ComponentSystem(form, A, ksp, shared_csr))
        return systems * dim if shared else systems

    def _compile(self) -> None:
        """The forms, matrices and KSPs of the sub-steps (once; the fixed matrices
        assembled here: the component mass M, p div v and grad p . v of each component)."""
        rtol = self.scene.numerics.rtol
        a0 = self.bdf[0]
        dt, nu = self.dt, self.nu
        dim = self.mesh.geometry.dim
        us, vs = ufl.TrialFunction(self.Vs), ufl.TestFunction(self.Vs)
        phi, q = ufl.TrialFunction(self.Q), ufl.TestFunction(self.Q)
        self._mass = self._fixed_matrix(us * vs * ufl.dx)
        # B_i = (p, d_i v) and G_i = (d_i p, v), rows of Vs, columns of Q
        self._div = [self._fixed_matrix(phi * vs.dx(i) * ufl.dx) for i in range(dim)]
        self._grad = [self._fixed_matrix(phi.dx(i) * vs * ufl.dx) for i in range(dim)]
        self._ut = [fem.Function(self.Vs) for _ in range(dim)]      # the components of u~
        self._work = compat.ghosted_vector(self.Vs)
        self._work2 = self._work.duplicate()
        # 1. tentative velocity, component by component
        self._momentum = self._component_systems(lambda u, v: self._momentum_forms(u, v)[0],
                                                 MOMENTUM, "bcgs", "bjacobi",
                                                 self.forcing is None and self._same_dofs,
                                                 per_step=True)
        extra = [self._momentum_forms(component_field(us, i, dim), component_field(vs, i, dim))[1]
                 for i in range(dim)]
        self._L1 = [None if L is None else fem.form(L) for L in extra]
        self._b1 = [compat.ghosted_vector(self.Vs) for _ in range(dim)]
        self._ksp1 = self._momentum[0].ksp
        # 2. pressure Poisson (matrix fixed): div u = 0 of eq. (1) enforced; its right-hand
        # side -(a0/dt)(div u~, q) is -(a0/dt) sum_i B_i^T u~_i
        self._a2 = fem.form(ufl.inner(ufl.grad(phi), ufl.grad(q)) * ufl.dx)
        self._A2 = compat.assemble_matrix(self._a2, bcs=self.pressure_bcs)
        self._A2.assemble()
        self._nullspace = None
        if not self.pressure_bcs:
            self._nullspace = PETSc.NullSpace().create(constant=True, comm=self.comm)
            self._A2.setNullSpace(self._nullspace)
        self._ksp2 = self._pressure_solver(rtol)
        self._b2 = compat.ghosted_vector(self.Q)
        # 3. velocity correction (mass matrix fixed, velocity BCs kept), by component;
        # right-hand side M u~_i - (dt/a0) G_i phi
        # (2D serial: LU once, 0.32 against 0.89 ms a component for Jacobi-CG, ~10
        # iterations; on 2 ranks MUMPS's solve costs 2-3x Jacobi-CG; 3D: Jacobi-CG, ~17
        # iterations, without the fill of a 3D factor)
        self._correction = self._component_systems(
            lambda u, v: ufl.inner(u, v) * ufl.dx, CORRECTION, "cg", "jacobi", self._same_dofs,
            "petsc" if dim == 2 and self.comm.size == 1 else None)
        for i, system in enumerate(self._correction[:1] if self._same_dofs else self._correction):
            compat.assemble_matrix(system.A, system.form, bcs=self._component_bcs[i])
            system.A.assemble()
        self._b3 = [compat.ghosted_vector(self.Vs) for _ in range(dim)]
        self._ksp3 = self._correction[0].ksp
        # 4. rotational pressure update (mass matrix of Q)
        if self.rotational:
            self._a4 = fem.form(phi * q * ufl.dx)
            self._L4 = fem.form((self.p + self.phi - nu * ufl.div(self.u_tent)) * q * ufl.dx)
            self._A4 = compat.assemble_matrix(self._a4)
            self._A4.assemble()
            self._b4 = compat.create_vector(self._L4)
            self._ksp4 = krylov_solver(self.comm, self._A4, PRESSURE_UPDATE, "cg", "jacobi",
                                       rtol, self.options)

    def _pressure_solver(self, rtol: float) -> PETSc.KSP:
        """CG on the pressure Poisson matrix, which never changes, around its factor.

        2D: a serial Cholesky factor (PETSc's), on several ranks of the whole matrix on
        every rank (PCREDUNDANT: the right-hand side gathered, no parallel triangular
        solve).  CG converges in one iteration.  DFG 2D-2 level 1 on 2 ranks: 0.5-0.6
        against 5-6.5 ms a solve for MUMPS's parallel factor; the closed cavity: 0.4 / 0.7
        ms (1 / 2 ranks) against 3.5 / 2.8 for AMG-CG (7 iterations).  Without an outflow
        the matrix is singular (the constants): the zero pivot is shifted and CG, with the
        null space removed, stops on the true residual, so a poor factor costs
        iterations, not accuracy.  3D: MUMPS's parallel Cholesky with an outflow
        (15 ms CPU against 47 for AMG-CG, 2 ranks), else AMG-CG (a 3D factor fills in).
        """
        parallel = self.comm.size > 1
        if self.mesh.topology.dim == 2:
            sub = "redundant_" if parallel else ""
            setup = {sub + "pc_type": "cholesky", sub + "pc_factor_mat_solver_type": "petsc"}
            if self._nullspace is not None:
                setup[sub + "pc_factor_shift_type"] = "nonzero"
                setup["ksp_norm_type"] = "unpreconditioned"
            return krylov_solver(self.comm, self._A2, PRESSURE, "cg",
                                 "redundant" if parallel else "cholesky", rtol, self.options,
                                 setup_options=setup)
        if self.pressure_bcs:
            return krylov_solver(self.comm, self._A2, PRESSURE, "cg", "cholesky", rtol,
                                 self.options, "mumps" if parallel else "petsc")
        return krylov_solver(self.comm, self._A2, PRESSURE, "cg", "hypre", rtol, self.options)

    def _fixed_matrix(self, a: ufl.Form) -> PETSc.Mat:
        """A matrix assembled once, without boundary conditions."""
        A = compat.assemble_matrix(fem.form(a))
        A.assemble()
        return A

    @staticmethod
    def options_prefixes(scene: "Scene") -> tuple[str, ...]:
        rotational = scene.numerics.projection == "rotational"
        return (MOMENTUM, PRESSURE, CORRECTION) + ((PRESSURE_UPDATE,) if rotational else ())

    def _state_functions(self) -> dict[str, fem.Function]:
        return {**super()._state_functions(), "u_tent": self.u_tent, "phi": self.phi}

    def load_state(self, state: typing.Mapping[str, typing.Any]) -> None:
        super().load_state(state)
        self._extrapolate()               # u* of the restored levels (as the sum was)

    @property
    def forced_velocity(self) -> fem.Function:
        """The tentative velocity u*: the forcing acts in step 1, and the correction
        u = u* - dt/a0 grad(phi) would enter eq. (7) multiplied by gamma/dt."""
        return self.u_tent

    def _supg_terms(self, u, v) -> tuple[ufl.Form, ufl.Form]:
        """Consistent streamline-upwind stabilisation of the tentative step: the strong
        residual of step 1 (without the forcing) tested with tau (u*.grad) v,
        tau = ((2 a0/dt)^2 + (2|u*|/h)^2 + 9 (4 nu/h^2)^2)^(-1/2)."""
        a0, a1, a2 = self.bdf
        dt, nu = self.dt, self.nu
        adv = self._advecting()
        h = ufl.CellDiameter(self.mesh)
        speed = ufl.sqrt(ufl.inner(adv, adv) + 1e-12)
        tau = ((2 * a0 / dt) ** 2 + (2 * speed / h) ** 2 + 9 * (4 * nu / h**2) ** 2) ** -0.5
        test = tau * ufl.dot(ufl.grad(v), adv)
        lhs = ((a0 / dt) * u + ufl.dot(ufl.grad(u), adv) - nu * ufl.div(ufl.grad(u)))
        rhs = -(a1 * self.u_n + a2 * self.u_nn) / dt - ufl.grad(self.p)
        return ufl.inner(lhs, test) * ufl.dx, ufl.inner(rhs, test) * ufl.dx

    def _solve(self, ksp: PETSc.KSP, b: PETSc.Vec, x: fem.Function, what: str,
               system: _ComponentSystem | None = None) -> None:
        vec = compat.petsc_vec(x)
        x0 = vec.copy() if what == "momentum" else None
        ksp.solve(b, vec)
        if ksp.getConvergedReason() < 0 and system is not None and system.age > 1:
            # a kept preconditioner first gets refreshed (the matrix's state bumped, so
            # that PETSc sets it up again): only then the fallbacks below
            ksp.getPC().setReusePreconditioner(False)
            system.A.assemble()
            system.age = 1
            x0.copy(vec)
            ksp.solve(b, vec)
        if ksp.getConvergedReason() < 0 and what == "momentum" and ksp.getType() not in ("preonly", "gmres"):
            # BiCGStab's residual is not monotone: with the forcing's gamma/dt in the matrix
            # it can break down or exceed the divergence tolerance (seen in the dense
            # 50-disk cavity at t 0.27-1.97 s).  GMRES with the same ILU cannot diverge;
            # it is tried first, the direct solve only if it fails too
            reason, kind = ksp.getConvergedReason(), ksp.getType()
            ksp.setType("gmres")
            ksp.setGMRESRestart(100)
            x0.copy(vec)
            ksp.solve(b, vec)
            log.warning("fluid momentum solve: KSP reason %d at t = %.6g with %s/%s; GMRES %s, "
                        "and is used for the momentum step from now on", reason, self.t, kind,
                        ksp.getPC().getType(),
                        "converged" if ksp.getConvergedReason() > 0 else "failed too")
        if ksp.getConvergedReason() < 0 and what == "momentum" and ksp.getType() != "preonly":
            # the forcing's gamma/dt can make ILU-preconditioned Krylov solves stall (seen
            # with order-0 forcing at D/20): go on with a direct solve of this sub-problem
            log.warning("fluid momentum solve: KSP reason %d at t = %.6g with %s/%s; "
                        "using LU (MUMPS) for the momentum step from now on",
                        ksp.getConvergedReason(), self.t, ksp.getType(), ksp.getPC().getType())
            ksp.setType("preonly")
            ksp.setInitialGuessNonzero(False)
            ksp.getPC().setType("lu")
            ksp.getPC().setFactorSolverType("mumps")
            x0.copy(vec)
            ksp.solve(b, vec)
        if ksp.getConvergedReason() < 0:
            raise RuntimeError(f"fluid {what} solve failed at t = {self.t:.6g}: KSP reason "
                               f"{ksp.getConvergedReason()}")
        x.x.scatter_forward()
        self.iterations[what] = self.iterations.get(what, 0) + ksp.getIterationNumber()

    def _momentum_matrices(self) -> None:
        """The momentum matrix of each system assembled without conditions, the lifting
        -A g_i of each component's right-hand side taken from it, then its Dirichlet rows
        and columns replaced by the identity (as dolfinx's assembly with bcs does)."""
        for i, system in enumerate(self._momentum):
            if i == 0 or self._momentum[i - 1] is not system:
                system.assemble()
            g = compat.petsc_vec(self._component_values[i])
            g.copy(self._work)
            self._work.scale(-1.0)
            system.A.multAdd(self._work, self._b1[i], self._b1[i])
            if i == len(self._momentum) - 1 or self._momentum[i + 1] is not system:
                system.A.zeroRowsColumns(self._bc_rows[i], 1.0)
                if system.ksp.getType() != "preonly":       # never a stale direct factor
                    system.keep_preconditioner(self.preconditioner_age,
                                               (float(self.bdf[0].value), float(self.dt.value)))
                system.ksp.setOperators(system.A)

    def _momentum_rhs(self, i: int) -> None:
        """b1_i <- (extra forms) - M (a1 u^n_i + a2 u^{n-1}_i)/dt + B_i p^n (no lifting yet)."""
        a1, a2 = (float(c.value) for c in self.bdf[1:])
        dt = float(self.dt.value)
        b = self._b1[i]
        with b.localForm() as loc:
            loc.set(0.0)
        if self._L1[i] is not None:
            compat.assemble_vector(b, self._L1[i])
            compat.ghost_update_add(b)
        m = self._maps[i]
        w = self._work
        with w.localForm() as loc:
            loc.array[:] = (-a1 / dt) * self.u_n.x.array[m] - (a2 / dt) * self.u_nn.x.array[m]
        self._mass.multAdd(w, b, b)
        self._div[i].multAdd(compat.petsc_vec(self.p), b, b)

    def _pressure_rhs(self) -> None:
        """b2 <- -(a0/dt) sum_i B_i^T u~_i = -(a0/dt)(div u~, q); phi = 0 rows (no lifting)."""
        b2 = self._b2
        b2.zeroEntries()
        for div, ut in zip(self._div, self._ut):
            div.multTransposeAdd(compat.petsc_vec(ut), b2, b2)
        b2.scale(-float(self.bdf[0].value) / float(self.dt.value))
        compat.set_bc(b2, self.pressure_bcs)
        if self._nullspace is not None:
            self._nullspace.remove(b2)

    def _correction_rhs(self, i: int) -> None:
        """b3_i <- M (u~_i - g_i) - (dt/a0) G_i phi (lifted), g_i on the Dirichlet rows."""
        b, w, w2 = self._b3[i], self._work, self._work2
        compat.petsc_vec(self._ut[i]).copy(w)
        w.axpy(-1.0, compat.petsc_vec(self._component_values[i]))
        self._mass.mult(w, b)
        self._grad[i].mult(compat.petsc_vec(self.phi), w2)
        b.axpy(-float(self.dt.value) / float(self.bdf[0].value), w2)
        compat.set_bc(b, self._component_bcs[i])

    def _solve_components(self, systems: list[_ComponentSystem], b: list[PETSc.Vec],
                          start: fem.Function, out: list[fem.Function], what: str) -> None:
        """out_i <- system_i^-1 b_i for every component i, from the initial guess start_i;
        u~ or u gets the components."""
        target = self.u_tent if what == "momentum" else self.u
        its = {id(system): 0 for system in systems}
        for i, (system, b_i, m) in enumerate(zip(systems, b, self._maps)):
            out[i].x.array[:] = start.x.array[m]
            self._solve(system.ksp, b_i, out[i], what, system)
            its[id(system)] += system.ksp.getIterationNumber()
            target.x.array[m] = out[i].x.array
        for system in systems:
            system.last = its[id(system)]
            if system.age <= 1:
                system.fresh = system.last

    def step(self) -> None:
        """Advance from t to t + dt (the momentum and correction solves by component,
        one pressure solve)."""
        self._advance_levels()
        self._extrapolate()
        self.t += float(self.dt.value)
        dim = self.mesh.geometry.dim
        # 1. tentative velocity (initial guess: u*)
        with self._timed("assembly"):
            if self.boundaries.time_dependent:
                self.boundaries.update(self.t)
                self._update_component_bcs()
            for i in range(dim):
                self._momentum_rhs(i)
            self._momentum_matrices()
            for i in range(dim):
                compat.set_bc(self._b1[i], self._component_bcs[i])
        with self._timed("solve"):
            self._solve_components(self._momentum, self._b1, self.u_star, self._ut, "momentum")
        # 2. pressure increment
        with self._timed("assembly"):
            self._pressure_rhs()
        with self._timed("solve"):
            self.phi.x.array[:] = 0.0
            self._solve(self._ksp2, self._b2, self.phi, "pressure")
        # 3. velocity correction
        with self._timed("assembly"):
            for i in range(dim):
                self._correction_rhs(i)
        with self._timed("solve"):
            self._solve_components(self._correction, self._b3, self.u_tent, self._ut, "correction")
        # 4. pressure update
        if self.rotational:
            with self._timed("assembly"):
                assemble_rhs(self._b4, self._L4, self._a4, [])
            with self._timed("solve"):
                self._solve(self._ksp4, self._b4, self.p, "pressure_update")
        else:
            self.p.x.array[:] += self.phi.x.array
        self._normalise_pressure()
        self.step_count += 1
