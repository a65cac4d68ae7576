"""Balanced truncation of sparse descriptor systems with low-rank Gramians (paper III.E, V.A).

For ``E x' = A x + B u``, ``y = C x`` with a stable pencil ``(A, E)`` and a
nonsingular sparse ``E`` the Gramians solve the generalized Lyapunov equations

    A P E^T + E P A^T + B B^T = 0,        A^T Q E + E^T Q A + C^T C = 0,

and the Hankel singular values are ``sqrt(eig(P E^T Q E))``, i.e. the singular values
of ``Zo^T E Zc`` for ``P ~ Zc Zc^T``, ``Q ~ Zo Zo^T`` (square-root method for
descriptor systems; Stykel 2004, Benner-Saak 2013).  No dense n x n matrix is ever
formed: the factors come from :mod:`offline.reduction.lr_adi` (one sparse LU per shift,
:mod:`offline.reduction.shifted_solver`).

**Truncation.**  ``Zo^T E Zc = U_o S U_c^T``; with the leading ``r`` singular
triplets ``V = Zc U_c1 S_1^{-1/2}``, ``W = Zo U_o1 S_1^{-1/2}``, so
``W^T E V = I_r``; the ROM is the Petrov-Galerkin projection of eq. (7),
``A_r = (W^T E V)^{-1} W^T A V`` etc.; the returned ``W`` already absorbs
``(W^T E V)^{-T}`` (a roundoff-size correction) so that ``W^T E V = I`` holds to
machine precision and the reduced model has ``E_r = I``.  The H-infinity error
bound ``2 sum_{i>r} sigma_i`` (Enns, Glover) holds for exact Gramians; with the
truncated low-rank ones it is approximate (the Hankel singular values beyond the
rank of the factors are missing from the sum), which is why the ADI residuals are
reported with it.

Singular ``E`` (algebraic rows) is not supported here: separate the algebraic part
first (``offline.model_import`` says what is supported), and an unstable part with
:mod:`offline.reduction.unstable_part`.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from offline.reduction.lr_adi import DEFAULT_SHIFT_REUSE, LowRankGramian, lr_adi_gramians
from offline.reduction.shifted_solver import ShiftedSolver
from rompc_core.systems import DescriptorSystem, SystemShapeError

_EPS = np.finfo(float).eps


def _check_nonsingular_e(E: sp.csr_matrix) -> None:
    """Cheap structural checks: a zero row or column (an algebraic equation) or a zero
    diagonal entry of a diagonal E makes E singular, which is not supported here."""
    rows = np.flatnonzero(np.diff(E.indptr) == 0)
    abs_e = abs(E)
    if rows.size == 0:
        rows = np.flatnonzero(np.asarray(abs_e.sum(axis=1)).ravel() == 0)
    cols = np.flatnonzero(np.asarray(abs_e.sum(axis=0)).ravel() == 0)
    if rows.size or cols.size:
        where = f"row {rows[0]}" if rows.size else f"column {cols[0]}"
        raise ValueError(
            f"E is singular ({where} is zero): balanced truncation here needs a nonsingular E; "
            "separate the algebraic equations first"
        )


@dataclass
class BTResult:
    """Balanced truncation of a descriptor system (``W^T E V = I_r``)."""

    V: np.ndarray  # n x r right basis
    W: np.ndarray  # n x r left basis, W^T E V = I
    hsv: np.ndarray  # Hankel singular values available from the low-rank factors
    order: int
    reduced: DescriptorSystem  # E_r = I
    error_bound: float  # 2 * sum(hsv[order:]) (approximate with low-rank Gramians)
    tail_ratio: float  # sum(hsv[order:]) / sum(hsv)
    controllability: LowRankGramian
    observability: LowRankGramian
    biorthogonality_error: float  # max |W^T E V - I| before the correction
    reduced_spectral_abscissa: float
    n_factorizations: int
    seconds: float


def _choose_order(hsv: np.ndarray, tail_tol: float) -> int:
    """Smallest r >= 1 with ``sum(hsv[r:]) / sum(hsv) <= tail_tol``."""
    total = hsv.sum()
    tails = np.concatenate([np.cumsum(hsv[::-1])[::-1], [0.0]]) / total  # tails[r]
    ok = np.flatnonzero(tails[1:] <= tail_tol) + 1
    return int(ok[0])


def balanced_truncation(
    sys: DescriptorSystem,
    order: int | None = None,
    tail_tol: float = 1e-3,
    adi_tol: float = 1e-10,
    *,
    shifts=None,
    max_iter: int = 1000,
    num_shifts: int = 8,
    biorth_tol: float = 1e-6,
    solver: ShiftedSolver | None = None,
    shift_reuse: int | None = DEFAULT_SHIFT_REUSE,
) -> BTResult:
    """Square-root balanced truncation of a stable ``sys`` with nonsingular ``E``.

    ``order``: the reduced order, or ``None`` for the smallest ``r`` with
    ``sum(hsv[r:]) / sum(hsv) <= tail_tol`` (paper V.A: ~0.1 % -> r = 20).
    """
    if not isinstance(sys, DescriptorSystem):
        raise TypeError(f"sys must be a DescriptorSystem, got {type(sys).__name__}")
    if order is None and not 0.0 < tail_tol < 1.0:
        raise ValueError(f"tail_tol must be in (0, 1), got {tail_tol}")
    if order is not None and (
        isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 1
    ):
        raise ValueError(f"order must be a positive integer or None, got {order!r}")
    if sys.m == 0 or sys.p == 0:
        raise SystemShapeError(f"sys needs inputs and outputs, got m={sys.m}, p={sys.p}")
    t0 = time.perf_counter()
    _check_nonsingular_e(sys.E)
    solver = solver or ShiftedSolver(sys.A, sys.E)
    if solver.n != sys.n:
        raise SystemShapeError(f"solver is for n={solver.n}, sys has n={sys.n}")
    gc, go = lr_adi_gramians(
        sys.A,
        sys.E,
        sys.B,
        sys.C,
        shifts,
        adi_tol,
        max_iter,
        num_shifts=num_shifts,
        solver=solver,
        shift_reuse=shift_reuse,
    )
    zc, zo = gc.Z, go.Z
    if zc.shape[1] == 0 or zo.shape[1] == 0:
        raise ValueError("sys has zero Hankel singular values (B or C is zero)")
    u_o, s, u_ct = sla.svd(zo.T @ (sys.E @ zc), full_matrices=False)
    avail = int(np.sum(s > s[0] * max(zc.shape[1], zo.shape[1]) * _EPS))
    hsv = s[:avail]
    if order is None:
        order = _choose_order(hsv, tail_tol)
    elif order > avail:
        raise ValueError(
            f"order={order} exceeds the {avail} nonzero Hankel singular values available "
            f"(ranks of the Gramian factors: {zc.shape[1]} and {zo.shape[1]})"
        )
    r = int(order)
    scale = 1.0 / np.sqrt(hsv[:r])
    V = zc @ (u_ct[:r].T * scale)
    W = zo @ (u_o[:, :r] * scale)
    er = W.T @ (sys.E @ V)
    dev = float(np.max(np.abs(er - np.eye(r))))
    if not dev <= biorth_tol:
        raise RuntimeError(
            f"W^T E V deviates from I by {dev:.2e} > biorth_tol={biorth_tol:g}: "
            f"hsv[{r - 1}] = {hsv[r - 1]:.3e} is too small for a stable projection; "
            "choose a smaller order"
        )
    W = W @ np.linalg.inv(er).T  # eq. (7): (W^T E V)^{-1} W^T, absorbed into W
    ar = W.T @ (sys.A @ V)
    reduced = DescriptorSystem(
        E=sp.identity(r, format="csr"),
        A=ar,
        B=W.T @ sys.B,
        C=sys.C @ V,
        Bw=None if sys.Bw is None else W.T @ sys.Bw,
        D=sys.D.copy(),
        input_names=list(sys.input_names),
        output_names=list(sys.output_names),
        disturbance_names=list(sys.disturbance_names),
        Dw=None if sys.Dw is None else sys.Dw.copy(),
    )
    alpha = float(np.max(np.linalg.eigvals(ar).real))
    if alpha >= 0:
        warnings.warn(
            f"the reduced model is not stable (spectral abscissa {alpha:.3g}); the low-rank "
            "Gramians may be too inaccurate (lower adi_tol)",
            RuntimeWarning,
            stacklevel=2,
        )
    tail = float(hsv[r:].sum())
    return BTResult(
        V=V,
        W=W,
        hsv=hsv,
        order=r,
        reduced=reduced,
        error_bound=2.0 * tail,
        tail_ratio=tail / float(hsv.sum()),
        controllability=gc,
        observability=go,
        biorthogonality_error=dev,
        reduced_spectral_abscissa=alpha,
        n_factorizations=solver.n_factorizations,
        seconds=time.perf_counter() - t0,
    )
