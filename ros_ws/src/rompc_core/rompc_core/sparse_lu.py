"""Sparse LU with a nested-dissection ordering of the O-grid's unknowns.

The flux stencil couples cells up to two apart in each index direction, so a
separator that splits the grid must be two cells thick.  Recursive bisection with
such separators (George's nested dissection, on the structured grid directly, so
no graph partitioner is needed) roughly halves the fill of SuperLU's default
COLAMD ordering and makes the factorisation about four times faster on the default
mesh.  The matrices are structurally symmetric and their factorisation needs no
pivoting for stability (diagonally dominant PTC matrices, implicit-Euler matrices,
and the steady Jacobian, checked by the residual of every solve in the tests), so
SuperLU runs with the given order and diagonal pivots; a factorisation that fails
falls back to COLAMD with partial pivoting.

Unknowns that do not live on the grid (the rigid-body states of the FOM) go last.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rompc_core.vehicle import N_RIGID

log = logging.getLogger(__name__)


def nested_dissection_cells(ni: int, nj: int, separator: int = 2, leaf: int = 4) -> np.ndarray:
    """Order of the cells (flat index ``i * nj + j``) of the periodic-in-i grid."""
    order: list[np.ndarray] = []

    def block(i0: int, i1: int, j0: int, j1: int) -> None:
        ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
        order.append((ii * nj + jj).reshape(-1))

    def split(i0: int, i1: int, j0: int, j1: int) -> None:
        di, dj = i1 - i0, j1 - j0
        if di <= 0 or dj <= 0:
            return
        if di * dj <= leaf * leaf or (di <= 2 * separator + 1 and dj <= 2 * separator + 1):
            block(i0, i1, j0, j1)
            return
        if di >= dj:
            im = (i0 + i1) // 2 - separator // 2
            split(i0, im, j0, j1)
            split(im + separator, i1, j0, j1)
            block(im, im + separator, j0, j1)
        else:
            jm = (j0 + j1) // 2 - separator // 2
            split(i0, i1, j0, jm)
            split(i0, i1, jm + separator, j1)
            block(i0, i1, jm, jm + separator)

    half = ni // 2
    split(separator, half, 0, nj)  # the ring is cut at i = 0 and i = ni/2
    split(half + separator, ni, 0, nj)
    block(half, half + separator, 0, nj)
    block(0, separator, 0, nj)
    cells = np.concatenate(order)
    if cells.size != ni * nj or np.unique(cells).size != ni * nj:
        raise AssertionError("nested dissection lost cells")  # pragma: no cover
    return cells


def grid_permutation(
    ni: int, nj: int, nvar: int = 4, n_extra: int = 0, extra_first: bool = False
) -> np.ndarray:
    """Permutation of an interleaved grid vector (``nvar`` per cell), extra unknowns last.

    ``extra_first`` says where the extra unknowns sit in the original vector (the FOM
    stores the rigid-body states first).
    """
    cells = nested_dissection_cells(ni, nj)
    grid = (nvar * cells[:, None] + np.arange(nvar)).reshape(-1)
    if extra_first:
        return np.concatenate([grid + n_extra, np.arange(n_extra)])
    return np.concatenate([grid, ni * nj * nvar + np.arange(n_extra)])


class OrderedLU:
    """LU of ``P M P^T`` for a fixed permutation ``perm``; solves in the original order."""

    def __init__(self, matrix: sp.spmatrix, perm: np.ndarray | None = None) -> None:
        matrix = sp.csc_matrix(matrix)
        self.shape = matrix.shape
        self.perm = perm
        self.fallback = False
        if perm is not None:
            permuted = matrix[perm][:, perm].tocsc()
            try:
                self._lu = spla.splu(
                    permuted,
                    permc_spec="NATURAL",
                    diag_pivot_thresh=0.0,
                    options={"SymmetricMode": True},
                )
            except RuntimeError as exc:
                log.warning("ordered LU failed (%s): falling back to COLAMD", exc)
                self.perm = None
        if self.perm is None:
            self.fallback = perm is not None
            self._lu = spla.splu(matrix)

    @property
    def fill(self) -> int:
        return int(self._lu.L.nnz + self._lu.U.nnz)

    def solve(self, rhs: np.ndarray, trans: str = "N") -> np.ndarray:
        """Solve ``M x = rhs`` (``trans="T"``: ``M^T x = rhs``); rhs (n,) or (n, k)."""
        if self.perm is None:
            return self._lu.solve(rhs, trans=trans)
        x = self._lu.solve(rhs[self.perm], trans=trans)
        out = np.empty_like(x)
        out[self.perm] = x
        return out


def grid_lu(matrix: sp.spmatrix, ni: int, nj: int) -> OrderedLU:
    """:class:`OrderedLU` of a fluid-sized matrix of the ``ni x nj`` grid."""
    return OrderedLU(matrix, grid_permutation(ni, nj))


class BorderedLU:
    """Solver for FOM-shaped matrices ``[[M11, M12], [M21, M22]]`` with a grid block ``M22``.

    The 6 rigid-body rows and columns couple to almost every fluid cell (``G0``,
    ``C0`` are dense columns), which would ruin the sparsity of a plain LU.  Instead
    ``M22`` (fluid, n_CFD x n_CFD) is factorised in nested-dissection order and the
    rigid-body unknowns are eliminated through the 6 x 6 Schur complement
    ``S = M11 - M12 M22^-1 M21`` (block elimination; exact up to round-off).
    """

    def __init__(self, matrix: sp.spmatrix, ni: int, nj: int, n_head: int = N_RIGID) -> None:
        m = sp.csr_matrix(matrix)
        self.n_head = n_head
        self.shape = m.shape
        self.m11 = m[:n_head, :n_head].toarray()
        self.m12 = m[:n_head, n_head:].tocsr()
        self.m21 = m[n_head:, :n_head].tocsc()
        self.lu22 = OrderedLU(m[n_head:, n_head:], grid_permutation(ni, nj))
        self.y21 = self.lu22.solve(self.m21.toarray())  # M22^-1 M21
        self.schur = self.m11 - self.m12 @ self.y21
        self.z12 = self.lu22.solve(self.m12.toarray().T, trans="T")  # M22^-T M12^T

    def solve(self, rhs: np.ndarray, trans: str = "N") -> np.ndarray:
        """Solve ``M x = rhs`` (``trans="T"``: ``M^T x = rhs``); rhs (n,) or (n, k)."""
        h = self.n_head
        b1, b2 = rhs[:h], rhs[h:]
        if trans == "N":
            t2 = self.lu22.solve(b2)
            x1 = np.linalg.solve(self.schur, b1 - self.m12 @ t2)
            x2 = t2 - self.y21 @ x1
        else:
            t2 = self.lu22.solve(b2, trans="T")
            x1 = np.linalg.solve(self.schur.T, b1 - self.m21.T @ t2)
            x2 = t2 - self.z12 @ x1
        return np.concatenate([x1, x2], axis=0)
