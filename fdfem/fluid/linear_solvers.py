"""PETSc solvers of the fluid schemes: one KSP (or SNES) per sub-solve, each with its own
options prefix, and the scene's ``[petsc.PREFIX]`` options applied to it.

Every builder sets fdfem's defaults, then the scene's options under the prefix
(:class:`SceneOptions`), then calls ``setFromOptions``: a scene (or ``-PREFIX...``
command-line options of PETSc) can change any choice made here.
"""
from __future__ import annotations

import typing
from contextlib import contextmanager

from petsc4py import PETSc

from fdfem import compat

__all__ = ["SceneOptions", "NO_OPTIONS", "SCHUR_DEFAULTS", "lu_solver", "krylov_solver",
           "schur_solver", "assemble_rhs", "assemble_system", "check_converged"]


class SceneOptions:
    """The ``[petsc.PREFIX]`` tables of a scene: ``{prefix: {key: value}}``.

    :meth:`applied` puts a prefix's options into PETSc's options database for the
    duration of a ``setFromOptions`` or a first solve (fieldsplit sub-solvers read
    theirs when the preconditioner is set up) and takes them out again, so that one
    solver's options never leak into another's.
    """

    def __init__(self, tables: typing.Mapping[str, typing.Mapping[str, typing.Any]]) -> None:
        self.tables = {p: dict(t) for p, t in tables.items()}

    @staticmethod
    def _text(value: typing.Any) -> str:
        if isinstance(value, bool):
            return "true" if value else "false"
        return str(value)

    @contextmanager
    def applied(self, prefix: str, defaults: typing.Mapping[str, str] | None = None):
        """The options of ``prefix`` set while the block runs; ``defaults`` (fdfem's
        choices) only where neither the scene nor the command line gives a value."""
        opts = PETSc.Options()
        table = dict(self.tables.get(prefix, {}))
        for key, value in (defaults or {}).items():
            if key not in table and not opts.hasName(prefix + key):
                table[key] = value
        previous = {}
        for key, value in table.items():
            name = prefix + key
            previous[name] = opts.getString(name) if opts.hasName(name) else None
            opts.setValue(name, self._text(value))
        try:
            yield
        finally:
            for name, old in previous.items():
                if old is None:
                    opts.delValue(name)
                else:
                    opts.setValue(name, old)


NO_OPTIONS = SceneOptions({})

# the sub-solvers of :func:`schur_solver` (read when the preconditioner is set up, i.e.
# at the first solve: apply them there with ``SceneOptions.applied(prefix, SCHUR_DEFAULTS)``)
SCHUR_DEFAULTS = {"pc_fieldsplit_type": "schur", "pc_fieldsplit_schur_fact_type": "upper",
                  "pc_fieldsplit_schur_precondition": "selfp",
                  "fieldsplit_u_ksp_type": "preonly", "fieldsplit_u_pc_type": "hypre",
                  "fieldsplit_u_pc_hypre_type": "boomeramg",
                  "fieldsplit_p_ksp_type": "preonly", "fieldsplit_p_pc_type": "hypre",
                  "fieldsplit_p_pc_hypre_type": "boomeramg"}


def _finish(solver: typing.Any, prefix: str, options: SceneOptions) -> None:
    solver.setOptionsPrefix(prefix)
    with options.applied(prefix):
        solver.setFromOptions()


def lu_solver(comm, A: PETSc.Mat, prefix: str, package: str,
              options: SceneOptions = NO_OPTIONS) -> PETSc.KSP:
    """A direct solve (``preonly`` + LU of ``package``, e.g. mumps)."""
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType(package)
    _finish(ksp, prefix, options)
    return ksp


def krylov_solver(comm, A: PETSc.Mat, prefix: str, ksp_type: str, pc_type: str,
                  rtol: float, options: SceneOptions = NO_OPTIONS,
                  factor_package: str | None = None) -> PETSc.KSP:
    """An iterative solve with a nonzero initial guess (the previous step's solution);
    ``factor_package`` (e.g. mumps) for a factorisation as preconditioner (pc lu/cholesky)."""
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setType(ksp_type)
    ksp.setTolerances(rtol=rtol, atol=1e-14, max_it=1000)
    ksp.setInitialGuessNonzero(True)
    pc = ksp.getPC()
    pc.setType(pc_type)
    if pc_type == "hypre":
        pc.setHYPREType("boomeramg")
    if factor_package is not None:
        pc.setFactorSolverType(factor_package)
    # bjacobi: sub-solver ILU(0) by PETSc's default
    _finish(ksp, prefix, options)
    return ksp


def schur_solver(comm, A: PETSc.Mat, prefix: str, fields: tuple[PETSc.IS, PETSc.IS],
                 rtol: float, options: SceneOptions = NO_OPTIONS) -> PETSc.KSP:
    """GMRES on the saddle-point system [[F, B^T], [B, 0]] of a Taylor--Hood step with a
    block-triangular (fieldsplit Schur, upper) preconditioner: one BoomerAMG cycle on
    the velocity block F (sub-prefix ``fieldsplit_u_``) and, for the Schur complement
    S = -B F^-1 B^T, S_p = -B diag(F)^-1 B^T (PETSc's ``selfp``; diag(F) ~ a0/dt M
    makes it the pressure Laplacian of the time-dependent problem) with one BoomerAMG
    cycle (``fieldsplit_p_``).  Flexible GMRES is not needed: every inner solve is one
    fixed preconditioner application.  Right preconditioning: ``numerics.rtol`` bounds
    the true residual relative to |b| (whose Dirichlet rows dominate it; rtol 1e-10 gives
    the LU forces to ~1e-8, the scene default 1e-8 to ~1e-6).  The sub-solvers' defaults
    (:data:`SCHUR_DEFAULTS`) must be applied around the first solve.
    """
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)            # before the splits: their sub-solvers inherit it
    ksp.setOperators(A)
    ksp.setType("gmres")
    ksp.setGMRESRestart(200)
    ksp.setPCSide(PETSc.PC.Side.RIGHT)      # the true residual is what rtol measures
    ksp.setNormType(PETSc.KSP.NormType.UNPRECONDITIONED)
    ksp.setTolerances(rtol=rtol, atol=1e-14, max_it=1000)
    ksp.setInitialGuessNonzero(True)
    pc = ksp.getPC()
    pc.setType("fieldsplit")
    pc.setFieldSplitIS(("u", fields[0]), ("p", fields[1]))
    with options.applied(prefix, SCHUR_DEFAULTS):
        ksp.setFromOptions()
    return ksp


def assemble_rhs(b: PETSc.Vec, L, a, bcs, x0: PETSc.Vec | None = None, scale: float = 1.0) -> None:
    """b <- L with Dirichlet lifting; ghosts added to owners; bc rows set (collective).
    With x0 (Newton) the bc rows hold scale * (g - x0)."""
    with b.localForm() as loc:
        loc.set(0.0)
    compat.assemble_vector(b, L)
    if x0 is None:
        compat.apply_lifting(b, [a], bcs=[bcs])
    else:
        compat.apply_lifting(b, [a], bcs=[bcs], x0=[x0], scale=scale)
    compat.ghost_update_add(b)
    compat.set_bc(b, bcs, x0, scale)


def assemble_system(A: PETSc.Mat, a, b: PETSc.Vec, L, bcs) -> None:
    """A <- a with bc rows of the identity, b <- L lifted (collective; what changes per step)."""
    A.zeroEntries()
    compat.assemble_matrix(A, a, bcs=bcs)
    A.assemble()
    assemble_rhs(b, L, a, bcs)


def check_converged(ksp: PETSc.KSP, what: str, t: float) -> None:
    """RuntimeError if the last solve of ``ksp`` diverged."""
    if ksp.getConvergedReason() < 0:
        raise RuntimeError(f"fluid {what} failed at t = {t:.6g}: KSP reason "
                           f"{ksp.getConvergedReason()}")
