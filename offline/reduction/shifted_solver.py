"""Sparse LU factorisations of ``A + p E`` for the shifts of the low-rank ADI iteration.

**Factorisations.**  One sparse LU of ``A + p E`` per distinct shift (complex for
complex shifts), after a fill-reducing nested-dissection ordering of the pattern of
``A + E`` computed once (:func:`rompc_core.sparse_lu.nested_dissection`), with diagonal
pivots by default (``pivot_threshold = 0``), as the other sparse LUs of the fluid
(:mod:`rompc_core.sparse_lu`); the first solve with every factorisation is checked by
its backward error and a factorisation that fails it is redone with partial pivoting.
Threshold pivoting (``pivot_threshold = 0.01``, the default until 2026-12-25) swapped
rows of the wing's ``i omega E - A`` up to ``omega`` = 100 and filled 28-30 M
nonzeros in L + U instead of the 17.0 M of the ordering, 10-11 s a factorisation
instead of about 4 s; with diagonal pivots every point of the ROM stage's check grid
passed the backward-error check (docs/benchmarks.md).  Fixed (cyclic)
shifts keep their factors; projection shifts are dropped after their last use.
(On a loaded machine threaded OpenBLAS makes SuperLU's complex factorisations many
times slower; a single BLAS thread, ``OPENBLAS_NUM_THREADS=1``, is the faster
setting for this code.)
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.reduction.errors import UnstableSystemError
from rompc_core.sparse_lu import nested_dissection
from rompc_core.systems import SystemShapeError

_SUPERLU_ORDERINGS = ("NATURAL", "MMD_ATA", "MMD_AT_PLUS_A", "COLAMD")


def _as_square_sparse(name: str, mat, n: int | None = None) -> sp.csr_matrix:
    if mat is None:
        raise ValueError(f"{name} is required")
    out = sp.csr_matrix(mat, dtype=float)
    if out.shape[0] != out.shape[1]:
        raise SystemShapeError(f"{name} must be square, got {out.shape}")
    if n is not None and out.shape[0] != n:
        raise SystemShapeError(f"{name} must be {n} x {n}, got {out.shape}")
    if not np.all(np.isfinite(out.data)):
        raise ValueError(f"{name} has non-finite entries")
    return out


class ShiftedSolver:
    """Sparse LU factorisations of ``A + p E``, one per shift, shared by all equations.

    ``solve(p, X, trans=True)`` solves with ``(A + p E)^T = A^T + p E^T`` (no
    conjugation), which is what the observability equation needs.
    """

    def __init__(
        self,
        A,
        E=None,
        *,
        ordering: str = "nd",
        pivot_threshold: float = 0.0,
        backward_tol: float = 1e-11,
    ) -> None:
        self.A = _as_square_sparse("A", A)
        n = self.A.shape[0]
        self.E = sp.identity(n, format="csr") if E is None else _as_square_sparse("E", E, n)
        if ordering == "nd":
            self.perm = nested_dissection(abs(self.A) + abs(self.E))
            self._permc = "NATURAL"
        elif ordering.upper() in _SUPERLU_ORDERINGS:
            self.perm = np.arange(n)
            self._permc = ordering.upper()
        else:
            raise ValueError(
                f"ordering must be 'nd' or one of {_SUPERLU_ORDERINGS}, got {ordering!r}"
            )
        if not 0.0 <= pivot_threshold <= 1.0:
            raise ValueError(f"pivot_threshold must be in [0, 1], got {pivot_threshold}")
        self.pivot_threshold = pivot_threshold
        self.backward_tol = backward_tol
        p = self.perm
        self._Ap = self.A[p][:, p].tocsc()
        self._Ep = self.E[p][:, p].tocsc()
        self._norm_a = float(spla.norm(self.A, 1))
        self._norm_e = float(spla.norm(self.E, 1))
        self._lu: dict[complex, spla.SuperLU] = {}
        self._checked: set[complex] = set()
        self.n_factorizations = 0
        self.factor_seconds = 0.0
        self.solve_seconds = 0.0

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    def _matrix(self, p: complex) -> sp.csc_matrix:
        if p.imag == 0.0:
            return (self._Ap + p.real * self._Ep).tocsc()
        return (self._Ap.astype(complex) + p * self._Ep).tocsc()

    def factor(self, p: complex, *, partial_pivoting: bool = False) -> spla.SuperLU:
        """The (cached) LU of ``A + p E`` in the solver's ordering."""
        key = complex(p)
        lu = self._lu.get(key)
        if lu is not None and not partial_pivoting:
            return lu
        t0 = time.perf_counter()
        mat = self._matrix(key)
        try:
            if partial_pivoting:
                lu = spla.splu(mat, permc_spec="COLAMD", diag_pivot_thresh=1.0)
            else:
                lu = spla.splu(mat, permc_spec=self._permc, diag_pivot_thresh=self.pivot_threshold)
        except RuntimeError as exc:  # "Factor is exactly singular"
            raise UnstableSystemError(
                f"A + p E is singular for the shift p = {key:.6g}: the pencil (A, E) has the "
                f"eigenvalue {-key:.6g} (ADI needs a stable pencil)",
                eigenvalue=-key,
            ) from exc
        self.factor_seconds += time.perf_counter() - t0
        self.n_factorizations += 1
        self._lu[key] = lu
        return lu

    def release(self, p: complex | None = None) -> None:
        """Drop the factors of ``p`` (all factors if ``p`` is None)."""
        if p is None:
            self._lu.clear()
        else:
            self._lu.pop(complex(p), None)

    def apply_e(self, X: np.ndarray, trans: bool = False) -> np.ndarray:
        return self.E.T @ X if trans else self.E @ X

    def solve(self, p: complex, rhs: np.ndarray, trans: bool = False) -> np.ndarray:
        """``(A + p E)^{-1} rhs`` (``(A + p E)^{-T} rhs`` if ``trans``), backward-error checked."""
        key = complex(p)
        lu = self.factor(key)
        t0 = time.perf_counter()
        x = self._solve_with(lu, key, rhs, trans)
        if key not in self._checked:
            eta = self._backward_error(key, x, rhs, trans)
            if not eta <= self.backward_tol:
                lu = self.factor(key, partial_pivoting=True)
                x = self._solve_with(lu, key, rhs, trans)
                eta = self._backward_error(key, x, rhs, trans)
                if not eta <= 1e3 * self.backward_tol:
                    warnings.warn(
                        f"solve with A + p E, p = {key:.4g}: backward error {eta:.2e}",
                        RuntimeWarning,
                        stacklevel=2,
                    )
            self._checked.add(key)
        self.solve_seconds += time.perf_counter() - t0
        return x

    def _solve_with(self, lu: spla.SuperLU, p: complex, rhs: np.ndarray, trans: bool):
        dtype = complex if p.imag != 0.0 else float
        b = np.asarray(rhs, dtype=dtype)[self.perm]
        xp = lu.solve(np.ascontiguousarray(b), trans="T" if trans else "N")
        x = np.empty_like(xp)
        x[self.perm] = xp
        return x

    def _backward_error(self, p: complex, x: np.ndarray, b: np.ndarray, trans: bool) -> float:
        a, e = (self.A.T, self.E.T) if trans else (self.A, self.E)
        pp = p.real if p.imag == 0.0 else p
        r = a @ x + pp * (e @ x) - b
        scale = (self._norm_a + abs(p) * self._norm_e) * np.linalg.norm(x) + np.linalg.norm(b)
        return float(np.linalg.norm(r) / scale) if scale > 0 else 0.0
