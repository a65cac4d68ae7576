"""Sparse LU in a fixed fill-reducing order: nested dissection of the fluid unknowns.

Every fluid-sized factorisation of the pipeline and the plant is done in a *fluid
order*, a permutation of the fluid unknowns that the model carries
(``offline.aero_model.AeroVehicleModel.fluid_order``):

* :func:`grid_permutation` for our O-grid: the flux stencil couples cells up to two
  apart in each index direction, so a separator that splits the grid must be two
  cells thick; recursive bisection with such separators (George's nested
  dissection on the structured grid) roughly halves the fill of SuperLU's default
  COLAMD ordering and makes the factorisation about four times faster on the
  default mesh.
* :func:`nested_dissection` for any sparsity pattern (an imported model's mesh,
  which has no grid): the same bisection on the matrix graph with BFS-level
  separators.  On the default fluid matrix it fills 4.50 M nonzeros against the
  grid order's 4.98 M and COLAMD's 9.04 M, but takes 0.39 s to compute against
  0.02 s; the grid order is kept for our CFD so that the default bundle is the one
  it has always been.

The matrices are structurally symmetric and their factorisation needs no
pivoting for stability (diagonally dominant PTC matrices, implicit-Euler matrices,
and the steady Jacobian, checked by the residual of every solve in the tests), so
SuperLU runs with the given order and diagonal pivots; a factorisation that fails
falls back to COLAMD with partial pivoting.

In :func:`grid_permutation`, unknowns that do not live on the grid go last.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse import csgraph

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


def nested_dissection(pattern: sp.spmatrix, leaf_size: int = 64) -> np.ndarray:
    """Fill-reducing symmetric ordering of any sparsity pattern (automatic nested dissection).

    George's level-structure bisection: from a pseudo-peripheral vertex, the BFS level
    that halves the vertices is a separator (edges join equal or adjacent levels); the
    two sides are ordered recursively, the separator last.  Works on any graph.
    """
    g = abs(sp.csr_matrix(pattern))
    if g.shape[0] != g.shape[1]:
        raise ValueError(f"nested_dissection: the pattern must be square, got {g.shape}")
    g = (g + g.T).tocsr()
    g.setdiag(0)
    g.eliminate_zeros()
    g.data[:] = 1.0
    out: list[np.ndarray] = []

    def split(idx: np.ndarray) -> None:
        if idx.size <= leaf_size:
            out.append(idx)
            return
        sub = g[idx][:, idx]
        ncomp, labels = csgraph.connected_components(sub, directed=False)
        if ncomp > 1:
            sizes = np.bincount(labels)
            small = sizes[labels] <= leaf_size
            if small.any():
                out.append(idx[small])
            for c in np.flatnonzero(sizes > leaf_size):
                split(idx[labels == c])
            return
        start = 0
        for _ in range(2):
            start = csgraph.breadth_first_order(sub, start, directed=False)[0][-1]
        level = csgraph.shortest_path(sub, unweighted=True, directed=False, indices=start)
        level = level.astype(int)
        mid = int(np.searchsorted(np.cumsum(np.bincount(level)), idx.size / 2))
        low, high = level < mid, level > mid
        if not low.any() or not high.any():
            out.append(idx)
            return
        split(idx[low])
        split(idx[high])
        out.append(idx[level == mid])

    split(np.arange(g.shape[0]))
    perm = np.concatenate(out) if out else np.zeros(0, int)
    if perm.size != g.shape[0]:
        raise AssertionError("nested dissection lost unknowns")  # pragma: no cover
    return perm


def check_order(order: np.ndarray, n: int, what: str = "fluid order") -> np.ndarray:
    """``order`` as an int array if it is a permutation of ``0..n-1``; ValueError otherwise."""
    order = np.asarray(order)
    if (
        order.ndim != 1
        or order.size != n
        or not np.issubdtype(order.dtype, np.integer)
        or not np.array_equal(np.sort(order), np.arange(n))
    ):
        raise ValueError(f"{what} must be a permutation of 0..{n - 1}, got shape {order.shape}")
    return order.astype(np.int64, copy=False)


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


class BorderedLU:
    """Solver for FOM-shaped matrices ``[[M11, M12], [M21, M22]]`` with a fluid block ``M22``.

    The 6 rigid-body rows and columns couple to almost every fluid cell (``G0``,
    ``C0`` are dense columns), which would ruin the sparsity of a plain LU.  Instead
    ``M22`` (fluid, n_CFD x n_CFD) is factorised in the fluid order ``order`` and the
    rigid-body unknowns are eliminated through the 6 x 6 Schur complement
    ``S = M11 - M12 M22^-1 M21`` (block elimination; exact up to round-off).
    """

    def __init__(self, matrix: sp.spmatrix, order: np.ndarray, n_head: int = N_RIGID) -> None:
        m = sp.csr_matrix(matrix)
        self.n_head = n_head
        self.shape = m.shape
        self.m11 = m[:n_head, :n_head].toarray()
        self.m12 = m[:n_head, n_head:].tocsr()
        self.m21 = m[n_head:, :n_head].tocsc()
        self.lu22 = OrderedLU(m[n_head:, n_head:], check_order(order, m.shape[0] - n_head))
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
