"""The monolithic step's matrix on the Taylor--Hood space W built from scalar component
matrices (the Krylov path of ``time.scheme = "coupled"``).

The velocity block F = (a0/dt) M + nu K + N(u*) (+ the forcing's and the backflow's
terms) does not couple the velocity components, so it is the scalar P_k matrix of one
component in each of the d diagonal blocks.  dolfinx's matrix of the vector (mixed)
form holds all d x d blocks of every node pair in its pattern, the off-diagonal ones
zeros, and its kernel computes them: at DFG 2D-2 level 2 its assembly costs 37 ms a
step (quiet machine), the scalar convection about 10 ms.  Here the pattern is the true
one (d scalar blocks, B and B^T, the pressure diagonal: 0.67 M entries against 1.05 M),
N is assembled on the scalar space (one form for all components when they share it, as
in the projection's component systems, ``spaces.component_field``), nu K + (a0/dt) M are fixed value arrays on
N's pattern, B is assembled once; each step writes the value array of the local rows
(in place on one rank, by ``MatUpdateMPIAIJWithArray`` on several).  The Dirichlet rows and columns get the
identity by ``MatZeroRowsColumns``, which also lifts the right-hand side.  Fewer
entries also make every GMRES product and the velocity block's ILU cheaper (the ILU(0)
of the full pattern keeps the cross-component zeros zero: same preconditioner).
"""
from __future__ import annotations

import ctypes
import typing

import numpy as np
import ufl
from dolfinx import fem
from petsc4py import PETSc

from fdfem import compat
from fdfem.native import loaded_library
from fdfem.fluid.spaces import TaylorHood

__all__ = ["ComponentStepMatrix"]


def _gather(comm, imap, owned: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """The values at the global indices ``wanted`` of a distributed array whose owned part
    (index map ``imap``) is ``owned`` (collective).  Matrix columns need it: dolfinx's
    sparsity pattern reaches dofs that are not ghosts of the dof map."""
    layout = PETSc.Vec().createMPI((imap.size_local, imap.size_global), comm=comm)
    layout.array[:] = owned
    target = PETSc.Vec().createSeq(len(wanted), comm=PETSc.COMM_SELF)
    where = PETSc.IS().createGeneral(np.asarray(wanted, dtype=PETSc.IntType), comm=PETSc.COMM_SELF)
    scatter = PETSc.Scatter().create(layout, where, target, None)
    scatter.scatter(layout, target, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
    out = target.array.copy()
    for obj in (scatter, where, target, layout):
        obj.destroy()
    return out


def _petsc_function(name: str) -> typing.Any:
    """A C function of the PETSc library this process has loaded (None if absent):
    petsc4py 3.18 does not wrap ``MatUpdateMPIAIJWithArray``."""
    path = loaded_library("libpetsc")
    if path is None:
        return None
    try:
        function = getattr(ctypes.CDLL(path), name)
    except (OSError, AttributeError):
        return None
    function.argtypes, function.restype = [ctypes.c_void_p, ctypes.c_void_p], ctypes.c_int
    return function


def _local_to_global(imap, local: np.ndarray) -> np.ndarray:
    """Global indices (int64) of local (owned, then ghost) indices: dolfinx's map."""
    return np.asarray(imap.local_to_global(np.asarray(local, dtype=np.int32)), dtype=np.int64)


class ComponentStepMatrix:
    """The step matrix A = [[F_1, .., 0, B_1^T], .., [0, .., F_d, B_d^T], [B_1 .. B_d, 0]]
    in W's numbering with the true sparsity, filled from the scalar matrices of each
    step, and the Dirichlet conditions applied with the lifting of the right-hand side.

    ``convection[i]`` is component i's scalar form of everything that changes per step
    (N(u*), forcing, backflow; the same Form object for components that share it);
    ``alpha`` is a0/dt at the time of the call.
    """

    A: PETSc.Mat

    def __init__(self, spaces: TaylorHood, Vs: fem.FunctionSpace,
                 convection: typing.Sequence[fem.Form], stokes: ufl.Form, mass: ufl.Form,
                 bcs: list, alpha: typing.Callable[[], float]) -> None:
        """``stokes`` (nu K - B - B^T) and ``mass`` (M) are the mixed forms on W of the LU
        path: their values are taken from their W matrices (assembled once, no
        conditions), so that both paths integrate with the same quadrature (a form's
        degree is that of its largest term: K alone gets 4, the Stokes form 5)."""
        W, V = spaces.W, spaces.V
        comm = W.mesh.comm
        dim = len(convection)
        self.alpha, self.bcs = alpha, bcs
        self.forms = list(convection)
        self._distinct = list(dict.fromkeys(self.forms))          # assembled once each
        self._N = {id(f): compat.create_matrix(f) for f in self._distinct}
        for form in self._distinct:       # every entry of the pattern inserted once
            compat.assemble_matrix(self._N[id(form)], form)
            self._N[id(form)].assemble()
        s_ia, s_ja, _ = next(iter(self._N.values())).getValuesCSR()   # the scalar pattern
        # W-local index of each scalar dof of each component
        w_imap, s_imap = W.dofmap.index_map, Vs.dofmap.index_map
        assert W.dofmap.index_map_bs == 1 and Vs.dofmap.index_map_bs == 1
        n_w = w_imap.size_local + w_imap.num_ghosts
        n_rows, n_global = w_imap.size_local, w_imap.size_global
        comp_w = [spaces.v_dofs[compat.sub_space_map(V, i, Vs)].astype(np.int64)
                  for i in range(dim)]
        is_p = np.zeros(n_w, dtype=bool)
        is_p[spaces.q_dofs] = True
        # each component's block: scalar row r, column c -> W rows/columns
        s_rows = np.repeat(np.arange(s_imap.size_local), np.diff(s_ia))
        n_s_owned = s_imap.size_local
        blocks = []
        for i in range(dim):
            w_rows = comp_w[i][s_rows]
            if np.any(w_rows >= n_rows):
                raise RuntimeError("an owned scalar dof is not an owned dof of W")
            owned = _local_to_global(w_imap, comp_w[i][:n_s_owned]).astype(float)
            blocks.append((w_rows, np.rint(_gather(comm, s_imap, owned, s_ja)).astype(np.int64)))
        del s_rows
        # the values of nu K and M there, looked up in the LU path's mixed matrices (one
        # at a time: their patterns hold all d x d velocity blocks), and the
        # coupling blocks B, B^T from the Stokes one
        self._stokes, self._mass = [], []
        for name, form, out in (("stokes", stokes, self._stokes), ("mass", mass, self._mass)):
            mat = compat.assemble_matrix(fem.form(form))
            mat.assemble()
            ia, ja, va = mat.getValuesCSR()
            mat.destroy()
            keys = np.repeat(np.arange(n_rows, dtype=np.int64) * n_global, np.diff(ia))
            keys += ja
            for w_rows, w_cols in blocks:
                key = w_rows * n_global + w_cols
                at = np.minimum(np.searchsorted(keys, key), len(keys) - 1)
                if np.any(keys[at] != key):
                    raise RuntimeError(f"the {name} matrix lacks a velocity entry")
                out.append(va[at])
            if name == "stokes":
                b_rows = keys // n_global
                del keys
                col_is_p = _gather(comm, w_imap, is_p[:n_rows].astype(float), ja) > 0.5
                keep = is_p[b_rows] != col_is_p                   # u-p and p-u entries
                rows, cols, vals = [b_rows[keep]], [ja[keep].astype(np.int64)], [va[keep]]
                del b_rows, col_is_p, keep
            del ia, ja, va
        # the pressure diagonal (zeros; 1 where a pin's row gets the identity)
        p_owned = np.flatnonzero(is_p[:n_rows])
        rows.append(p_owned)
        cols.append(_local_to_global(w_imap, p_owned))
        vals.append(np.zeros(len(p_owned)))
        n_fixed = sum(len(r) for r in rows)
        for w_rows, w_cols in blocks:
            rows.append(w_rows)
            cols.append(w_cols)
            vals.append(np.zeros(len(w_rows)))
        n_s = len(blocks[0][0])
        del blocks
        rows_all, cols_all = np.concatenate(rows), np.concatenate(cols)
        order = np.lexsort((cols_all, rows_all))
        if np.any((np.diff(rows_all[order]) == 0) & (np.diff(cols_all[order]) == 0)):
            raise RuntimeError("component blocks overlap the coupling blocks")
        where = np.empty_like(order)
        where[order] = np.arange(len(order))
        self._pos = [where[n_fixed + i * n_s: n_fixed + (i + 1) * n_s] for i in range(dim)]
        self._base = np.concatenate(vals)[order]
        self._ia = np.concatenate([[0], np.cumsum(np.bincount(rows_all, minlength=n_rows))]
                                  ).astype(PETSc.IntType)
        self._ja = cols_all[order].astype(PETSc.IntType)
        self._va = self._base.copy()
        # the values are written in place (one rank: the matrix holds ``_va`` itself;
        # several: MatUpdateMPIAIJWithArray copies them in CSR order); setValuesCSR
        # (9 ms a step at level 2, a search per entry) only without that function
        self.A = PETSc.Mat().createAIJWithArrays(
            ((n_rows, n_global), (n_rows, n_global)), (self._ia, self._ja, self._va), comm=comm)
        self.A.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.A.setOption(PETSc.Mat.Option.KEEP_NONZERO_PATTERN, True)
        self._update = None if comm.size == 1 else _petsc_function("MatUpdateMPIAIJWithArray")
        # the Dirichlet rows (owned, global) and their values g as a W vector
        dofs = [bc.dof_indices()[0] for bc in bcs]
        dofs = np.unique(np.concatenate(dofs)) if dofs else np.zeros(0, np.int64)
        dofs = dofs[dofs < n_rows]
        self._bc_rows = _local_to_global(w_imap, dofs).astype(PETSc.IntType)
        self._g = compat.ghosted_vector(W)
        self.entries = len(self._ja)
        # the entries MatZeroRowsColumns changes outside the component blocks (which
        # are rewritten anyway): restored from the base values before each step
        is_bc = np.zeros(n_rows)
        is_bc[dofs] = 1.0
        col_bc = _gather(comm, w_imap, is_bc, self._ja.astype(np.int64)) > 0.5
        row_bc = np.repeat(is_bc > 0.5, np.diff(self._ia))
        in_block = np.zeros(len(self._ja), dtype=bool)
        for pos in self._pos:
            in_block[pos] = True
        self._restore = np.flatnonzero((row_bc | col_bc) & ~in_block)
        self._fixed: list[np.ndarray] = []          # nu K + alpha M of each block
        self._fixed_alpha: float | None = None
        # the velocity mass matrix in W's numbering (right-hand sides M w)
        m_rows = np.concatenate(rows[-dim:])
        m_cols = np.concatenate(cols[-dim:])
        m_order = np.lexsort((m_cols, m_rows))
        self._mass_csr = (
            np.concatenate([[0], np.cumsum(np.bincount(m_rows, minlength=n_rows))]
                           ).astype(PETSc.IntType),
            m_cols[m_order].astype(PETSc.IntType), np.concatenate(self._mass)[m_order])
        self.M = PETSc.Mat().createAIJWithArrays(
            ((n_rows, n_global), (n_rows, n_global)), self._mass_csr, comm=comm)

    def assemble(self, b: PETSc.Vec) -> None:
        """A <- this step's matrix with identity Dirichlet rows and columns; b (assembled,
        ghosts added, no lifting) <- b - A[:, bc] g, g on the Dirichlet rows (collective)."""
        alpha = self.alpha()
        values = {}
        for form in self._distinct:
            N = self._N[id(form)]
            N.zeroEntries()
            compat.assemble_matrix(N, form)
            N.assemble()
            values[id(form)] = N.getValuesCSR()[2]
        if alpha != self._fixed_alpha:
            self._fixed = [stokes + alpha * mass for stokes, mass in zip(self._stokes, self._mass)]
            self._fixed_alpha = alpha
        va = self._va
        va[self._restore] = self._base[self._restore]
        for form, pos, fixed in zip(self.forms, self._pos, self._fixed):
            va[pos] = values[id(form)] + fixed
        if self.A.comm.size > 1:
            if self._update is None:
                self.A.setValuesCSR(self._ia, self._ja, va)
            elif self._update(self.A.handle, va.ctypes.data) != 0:
                raise RuntimeError("MatUpdateMPIAIJWithArray failed")
        self.A.assemble()                      # a new state: the KSP sees a new matrix
        g = self._g
        with g.localForm() as loc:
            loc.set(0.0)
        compat.set_bc(g, self.bcs)
        self.A.zeroRowsColumns(self._bc_rows, 1.0, g, b)
