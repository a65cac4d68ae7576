"""Eliminating the algebraic equations of an index-1 descriptor system.

A CFD or FEM model often carries boundary conditions or constraints as algebraic rows:
rows ``R`` of ``E`` that are entirely zero.  Split the rows into ``D`` (differential)
and ``R``, and the unknowns into ``N`` and ``K`` (``|K| = |R|``, the algebraic
variables, chosen below)::

    E_DN x_N' + E_DK x_K' = A_DN x_N + A_DK x_K + B_D u + Bw_D w
                        0 = A_RN x_N + A_RK x_K + B_R u + Bw_R w

The system has index 1 iff ``[E_D; A_R]`` is nonsingular; for any ``K`` with ``A_RK``
nonsingular this is (Schur complement) iff ``E~ = E_DN + E_DK S`` is nonsingular,
``S = -A_RK^{-1} A_RN``.  With ``x_K = S x_N + T_u u + T_w w`` (``T = -A_RK^{-1} B_R``)::

    E~ x_N' + E_DK T_u u' + E_DK T_w w' = A~ x_N + B^ u + Bw^ w,     A~ = A_DN + A_DK S

**Columns of E that do not vanish** (``E_DK != 0``: a boundary value that also appears
in its neighbours' mass rows) bring the input's derivative.  The state change
``x^ = x_N + G_u u + G_w w`` with ``E~ G_u = E_DK T_u``, ``E~ G_w = E_DK T_w`` (one sparse
LU of ``E~``, ``m + q`` solves) removes it exactly::

    E~ x^' = A~ x^ + (B^ - A~ G_u) u + (Bw^ - A~ G_w) w
         y = C~ x^ + (D + C_K T_u - C~ G_u) u + (Dw + C_K T_w - C~ G_w) w,  C~ = C_N + C_K S

so inputs that enter only through the algebraic rows reach the output through a
feed-through ``D``, and disturbances through their own ``Dw``.  The transfer functions
(of ``u`` and of ``w``) are unchanged.  When the zero rows are matched by zero columns
(``E_DK = 0``, the classic ``E = [[E11, 0], [0, 0]]``), ``G = 0`` and ``x^ = x_N``.

**Choosing K**: the zero columns of ``E`` when there are exactly ``|R|`` of them and
``A_RK`` is nonsingular; otherwise, per algebraic row in turn, its largest entry among
the unused columns (zero columns of ``E`` first), checked by a sparse LU of ``A_RK``;
failing that, a column-pivoted QR of ``A_R`` restricted to its nonzero columns.

Singularity (of ``E``, ``E~``, ``A_RK``) is judged by a sparse LU of the
row-equilibrated matrix (SuperLU reports a structurally singular one as exactly
singular), then a pivot-ratio test at machine precision: a nonsingular but extremely
ill-conditioned block is accepted, an exactly or numerically singular one refused.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.model_import.errors import ModelImportError
from rompc_core.systems import DescriptorSystem

MAX_ALGEBRAIC = 20000
_QR_MAX = 4000  # rows x nonzero columns of A_R beyond which the dense QR is not tried


@dataclass(frozen=True)
class AlgebraicStructure:
    """Zero rows of E (algebraic equations) and the algebraic variables chosen for them."""

    rows: np.ndarray
    cols: np.ndarray  # the zero columns of E (the variables K may come from elsewhere)

    @property
    def n_algebraic(self) -> int:
        return int(self.rows.size)


def algebraic_structure(sys: DescriptorSystem) -> AlgebraicStructure:
    """The entirely zero rows and columns of ``E`` (explicit zeros ignored)."""
    e = sp.csr_matrix(sys.E, copy=True)
    e.eliminate_zeros()
    rows = np.flatnonzero(np.diff(e.indptr) == 0)
    cols = np.flatnonzero(np.bincount(e.indices, minlength=e.shape[1]) == 0)
    return AlgebraicStructure(rows=rows, cols=cols)


def lu_solver(m: sp.spmatrix) -> Callable[[np.ndarray], np.ndarray] | None:
    """Solver for ``M z = b`` from a row-equilibrated sparse LU, or None if singular."""
    m = sp.csr_matrix(m)
    n = m.shape[0]
    if n == 0:
        return lambda b: np.zeros((0,) + np.shape(b)[1:])
    # no structural_rank pre-check: scipy's matching stalls on some real mesh patterns
    # (10k-1M states); SuperLU itself reports a structurally singular M as exactly singular
    rmax = np.asarray(abs(m).max(axis=1).todense()).ravel()
    if np.any(rmax == 0):
        return None
    scale = 1.0 / rmax
    try:
        lu = spla.splu(sp.csc_matrix(sp.diags(scale) @ m))
    except RuntimeError:  # "Factor is exactly singular"
        return None
    pivots = np.abs(lu.U.diagonal())
    if pivots.min() <= np.finfo(float).eps * n * pivots.max():
        return None

    def solve(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        return lu.solve(scale[:, None] * b if b.ndim == 2 else scale * b)

    return solve


def few(idx: np.ndarray, k: int = 8) -> str:
    head = ", ".join(str(int(i)) for i in idx[:k])
    return f"[{head}{', ...' if idx.size > k else ''}]"


def _greedy_columns(a_r: sp.csr_matrix, prefer: np.ndarray) -> np.ndarray:
    """Per row of ``a_r``, its largest entry among unused columns, ``prefer`` first."""
    preferred = np.zeros(a_r.shape[1], dtype=bool)
    preferred[prefer] = True
    used = np.zeros(a_r.shape[1], dtype=bool)
    out = np.empty(a_r.shape[0], dtype=np.int64)
    for i in range(a_r.shape[0]):
        lo, hi = a_r.indptr[i], a_r.indptr[i + 1]
        cols, vals = a_r.indices[lo:hi], np.abs(a_r.data[lo:hi])
        free = ~used[cols] & (vals > 0)
        if not free.any():
            return np.zeros(0, dtype=np.int64)
        # a preferred column wins if its entry is within 1e-3 of the row's largest
        top = vals[free].max()
        pick = free & (vals >= 1e-3 * top) & preferred[cols]
        choice = (
            cols[pick][np.argmax(vals[pick])] if pick.any() else cols[free][np.argmax(vals[free])]
        )
        out[i] = choice
        used[choice] = True
    return out


def choose_algebraic_variables(sys: DescriptorSystem, st: AlgebraicStructure) -> np.ndarray:
    """``K`` of the module docstring (sorted); raises if no ``A_RK`` is nonsingular."""
    a_r = sp.csr_matrix(sys.A)[st.rows]
    if st.cols.size == st.rows.size and lu_solver(a_r[:, st.cols]) is not None:
        return st.cols
    k = _greedy_columns(a_r, st.cols)
    if k.size and lu_solver(a_r[:, k]) is not None:
        return np.sort(k)
    nz = np.flatnonzero(np.diff(sp.csc_matrix(a_r).indptr))
    if st.rows.size * nz.size <= _QR_MAX * _QR_MAX and nz.size >= st.rows.size:
        _, r, piv = sla.qr(a_r[:, nz].toarray(), mode="economic", pivoting=True)
        diag = np.abs(np.diag(r))
        if diag.size == st.rows.size and diag.min() > np.finfo(float).eps * nz.size * diag.max():
            k = np.sort(nz[piv[: st.rows.size]])
            if lu_solver(a_r[:, k]) is not None:
                return k
    raise ModelImportError(
        f"the {st.rows.size} algebraic equations (zero rows of E {few(st.rows)}) do not "
        "determine any set of as many unknowns: A[R, :] has no nonsingular square block, "
        "so the system is not of index 1 (higher index or a singular pencil)"
    )


def _check_nonsingular_e(sys: DescriptorSystem) -> None:
    if lu_solver(sys.E) is None:
        raise ModelImportError(
            "E is singular but has no entirely zero rows, so its algebraic equations cannot "
            "be identified structurally. Supported: nonsingular E of any structure, or "
            "index 1 with the algebraic equations as zero rows of E. Transform the model "
            "so that they are (or use a nonsingular E)"
        )


def is_index_one(sys: DescriptorSystem, *, max_algebraic: int = MAX_ALGEBRAIC) -> bool:
    """True if ``E`` is nonsingular, or singular of index 1 with zero rows (module doc)."""
    try:
        split_algebraic(sys, max_algebraic=max_algebraic)
    except ModelImportError:
        return False
    return True


def split_algebraic(
    sys: DescriptorSystem, *, max_algebraic: int = MAX_ALGEBRAIC
) -> DescriptorSystem:
    """Eliminate the algebraic equations of an index-1 system (module docstring).

    The result's state is ``x^ = x[N] + G_u u + G_w w`` (``x[N]`` itself when the zero
    rows of ``E`` are matched by zero columns), with the feed-throughs ``D``, ``Dw`` the
    elimination produces; a system with nonsingular ``E`` is returned unchanged.
    """
    st = algebraic_structure(sys)
    k = st.rows.size
    if k == 0:
        _check_nonsingular_e(sys)
        return sys
    if k > max_algebraic:
        raise ModelImportError(
            f"the algebraic block has {k} rows, more than max_algebraic = {max_algebraic}; "
            "eliminating it forms A_RK^{-1} A_RN column by column, which is meant for small "
            "algebraic parts (boundary conditions). Raise max_algebraic if memory allows"
        )
    n = sys.n
    kk = choose_algebraic_variables(sys, st)
    r_d, r_r = np.setdiff1d(np.arange(n), st.rows), st.rows
    c_n = np.setdiff1d(np.arange(n), kk)
    a, e = sp.csr_matrix(sys.A), sp.csr_matrix(sys.E)
    a_d, a_r, e_d = a[r_d], a[r_r], e[r_d]
    solve = lu_solver(a_r[:, kk])
    if solve is None:  # pragma: no cover - choose_algebraic_variables checked it
        raise ModelImportError("A[R, K] is singular")
    s_mat = -_solve_sparse_columns(solve, a_r[:, c_n])  # S = -A_RK^-1 A_RN
    e_dk, a_dk = e_d[:, kk], a_d[:, kk]
    e_t = sp.csr_matrix(e_d[:, c_n] + e_dk @ s_mat)
    a_t = sp.csr_matrix(a_d[:, c_n] + a_dk @ s_mat)
    e_solve = lu_solver(e_t)
    if e_solve is None:
        raise ModelImportError(
            f"index > 1: with the algebraic variables {few(kk)} determined by the zero rows "
            f"of E {few(r_r)}, the remaining E (E_DN + E_DK S) is singular, so the "
            "algebraic equations fix more than those variables (e.g. a pressure of an "
            "incompressible flow, index 2)"
        )
    c_n_mat, c_k = sys.C[:, c_n], sys.C[:, kk]
    c_t = c_n_mat + np.asarray((s_mat.T @ c_k.T).T)
    t_u = -solve(sys.B[r_r])
    b_t = sys.B[r_d] + a_dk @ t_u
    d_t = sys.D + c_k @ t_u
    bw_t = dw_t = None
    if sys.Bw is not None:
        t_w = -solve(sys.Bw[r_r])
        bw_t = sys.Bw[r_d] + a_dk @ t_w
        dw_t = sys.Dw + c_k @ t_w
    if e_dk.nnz:  # the state change that removes u' (and w') from the equations
        g_u = e_solve(np.asarray(e_dk @ t_u))
        b_t = b_t - a_t @ g_u
        d_t = d_t - c_t @ g_u
        if sys.Bw is not None:
            g_w = e_solve(np.asarray(e_dk @ t_w))
            bw_t = bw_t - a_t @ g_w
            dw_t = dw_t - c_t @ g_w
    return DescriptorSystem(
        E=e_t,
        A=a_t,
        B=b_t,
        C=c_t,
        Bw=bw_t,
        D=d_t,
        Dw=dw_t,
        input_names=list(sys.input_names),
        output_names=list(sys.output_names),
        disturbance_names=list(sys.disturbance_names),
    )


def _solve_sparse_columns(
    solve: Callable[[np.ndarray], np.ndarray], rhs: sp.spmatrix, chunk: int = 256
) -> sp.csr_matrix:
    """``A_RK^{-1} rhs`` as a sparse matrix, solving only for the nonzero columns."""
    rhs = sp.csc_matrix(rhs)
    nz = np.flatnonzero(np.diff(rhs.indptr))
    rows, cols, vals = [], [], []
    for start in range(0, nz.size, chunk):
        block = nz[start : start + chunk]
        sol = solve(rhs[:, block].toarray())
        i, j = np.nonzero(sol)
        rows.append(i)
        cols.append(block[j])
        vals.append(sol[i, j])
    if not rows:
        return sp.csr_matrix(rhs.shape)
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=rhs.shape
    )
