"""Exact sparse Jacobians by coloured complex-step differentiation.

For a real-analytic ``f``, ``Im f(x + i h e) / h = f'(x) e + O(h^2)`` with no
subtractive cancellation, so with ``h = 1e-30`` the result is the derivative to
machine precision (Squire & Trapp, SIAM Rev. 40, 1998): an exact Jacobian, like
forward-mode automatic differentiation.  Columns that never touch the same row are
perturbed together (graph colouring of the structured stencil), so the whole
Jacobian costs ``4 x n_colours`` complex residual evaluations.

The residual of cell (i, j) depends on the cells (i+a, j) and (i, j+b) with
|a|, |b| <= 2 (second-order MUSCL in each index direction, wall ghosts built from
j = 0, 1): the stencil :data:`CROSS2`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import numpy as np
import scipy.sparse as sp

STEP = 1e-30
CROSS2: tuple[tuple[int, int], ...] = tuple(
    [(a, 0) for a in (-2, -1, 0, 1, 2)] + [(0, b) for b in (-2, -1, 1, 2)]
)


@functools.lru_cache(maxsize=16)
def colour_cells(ni: int, nj: int, stencil: Sequence[tuple[int, int]] = CROSS2) -> np.ndarray:
    """Greedy distance-2 colouring of the periodic-in-i structured grid.

    Two cells get different colours whenever some output row depends on both (their
    stencils, centred on a common row, overlap).  Returns colours (ni, nj), read-only
    (cached: a pure function of the grid's size and the stencil).
    """
    offsets = {(a1 - a2, b1 - b2) for a1, b1 in stencil for a2, b2 in stencil}
    offsets.discard((0, 0))
    offs = np.array(sorted(offsets))
    colours = -np.ones((ni, nj), dtype=np.int64)
    # Sweep in j-major order: the pattern repeats, so greedy stays close to optimal.
    for j in range(nj):
        for i in range(ni):
            jj = j + offs[:, 1]
            ok = (jj >= 0) & (jj < nj)
            ii = (i + offs[ok, 0]) % ni
            used = colours[ii, jj[ok]]
            taken = np.zeros(len(offs) + 1, dtype=bool)
            taken[used[used >= 0]] = True
            colours[i, j] = int(np.argmin(taken))
    colours.setflags(write=False)
    return colours


def check_colouring(colours: np.ndarray, stencil: Sequence[tuple[int, int]] = CROSS2) -> bool:
    """True if no two cells of one colour fall in a common stencil."""
    ni, nj = colours.shape
    for i0 in range(ni):
        for j0 in range(nj):
            seen: set[int] = set()
            for a, b in stencil:
                j = j0 + b
                if 0 <= j < nj:
                    c = int(colours[(i0 + a) % ni, j])
                    if c in seen:
                        return False
                    seen.add(c)
    return True


def structured_jacobian(
    fun: Callable[[np.ndarray], np.ndarray],
    w: np.ndarray,
    colours: np.ndarray,
    stencil: Sequence[tuple[int, int]] = CROSS2,
    step: float = STEP,
) -> sp.csr_matrix:
    """Jacobian of ``fun`` at ``w`` (4, ni, nj) as a CSR matrix in interleaved ordering.

    ``fun`` maps a complex (4, ni, nj) field to a (k, ni, nj_out) array whose entry
    (., i, j) depends only on ``w[:, i + a, j + b]`` for ``(a, b)`` in ``stencil``.
    Rows are interleaved the same way: ``k * (i * nj_out + j) + component``.
    """
    nvar, ni, nj = w.shape
    ncol = int(colours.max()) + 1
    deriv = None
    for colour in range(ncol):
        mask = colours == colour
        for comp in range(nvar):
            wc = w.astype(complex)
            wc[comp][mask] += 1j * step
            out = np.imag(fun(wc)) / step
            if deriv is None:
                deriv = np.zeros((ncol, nvar) + out.shape)
            deriv[colour, comp] = out
    assert deriv is not None
    kout, _, nj_out = deriv.shape[2:]
    rows, cols, vals = [], [], []
    ii, jj = np.meshgrid(np.arange(ni), np.arange(nj_out), indexing="ij")
    for a, b in stencil:
        ci = (ii + a) % ni
        cj = jj + b
        ok = (cj >= 0) & (cj < nj)
        ri, rj, ci, cj = ii[ok], jj[ok], ci[ok], cj[ok]
        col_colour = colours[ci, cj]
        for comp_in in range(nvar):
            v = deriv[col_colour, comp_in, :, ri, rj]  # (npts, kout)
            r = kout * (ri * nj_out + rj)
            c = nvar * (ci * nj + cj) + comp_in
            for comp_out in range(kout):
                rows.append(r + comp_out)
                cols.append(c)
                vals.append(v[:, comp_out])
    mat = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(kout * ni * nj_out, nvar * ni * nj),
    )
    return mat.tocsr()


def complex_step_columns(
    fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, step: float = STEP
) -> np.ndarray:
    """Dense Jacobian of ``fun`` with respect to the small vector ``x`` (one column each)."""
    cols = []
    for k in range(x.size):
        xc = x.astype(complex)
        xc[k] += 1j * step
        cols.append(np.imag(fun(xc)).reshape(-1) / step)
    return np.stack(cols, axis=1)


def colour_pattern(pattern: sp.spmatrix) -> np.ndarray:
    """Greedy distance-2 colouring of the columns of a cell-dependence pattern.

    ``pattern[r, c]`` is nonzero when cell ``r``'s output depends on cell ``c``; two
    columns get different colours whenever some row depends on both.  For meshes whose
    stencil is not the 2-D :data:`CROSS2` (the 3-D O-H mesh with its slit).  Returns
    colours (n_cells,).
    """
    g = sp.csr_matrix(pattern, dtype=bool).astype(np.int8)
    conflict = (g.T @ g).tocsr()
    n = conflict.shape[0]
    colours = -np.ones(n, dtype=np.int64)
    indptr, indices = conflict.indptr, conflict.indices
    taken = np.zeros(n + 1, dtype=bool)
    for c in range(n):
        used = colours[indices[indptr[c] : indptr[c + 1]]]
        used = used[used >= 0]
        taken[used] = True
        colours[c] = int(np.argmin(taken))
        taken[used] = False
    return colours


def pattern_jacobian(
    fun: Callable[[np.ndarray], np.ndarray],
    w: np.ndarray,
    pattern: sp.spmatrix,
    colours: np.ndarray,
    step: float = STEP,
) -> sp.csr_matrix:
    """Jacobian of ``fun`` at ``w`` (nvar, *cells) by coloured complex steps, CSR.

    ``fun`` maps a complex field of ``w``'s shape to a (kout, *cells_out) array whose
    cell ``r`` (flat) depends only on the cells ``c`` with ``pattern[r, c] != 0``;
    ``colours`` from :func:`colour_pattern`.  Rows and columns are interleaved per cell
    (``kout * r + component``, ``nvar * c + component``).

    The triplets go into arrays allocated once (``pattern.nnz nvar kout`` entries,
    32-bit indices while they fit): 16 bytes an entry before the CSR conversion, where
    lists of 64-bit pieces and their concatenation had taken about 48 (the wing's level
    3: 2.5 GB for 41.8 M nonzeros; docs/benchmarks.md, "CFD stage").
    """
    nvar = w.shape[0]
    n_cells = int(np.prod(w.shape[1:]))
    coo = sp.coo_matrix(pattern)
    rows, cols = coo.row.astype(np.int64), coo.col.astype(np.int64)
    pair_colour = colours[cols]
    order = np.argsort(pair_colour, kind="stable")
    rows, cols, pair_colour = rows[order], cols[order], pair_colour[order]
    bounds = np.searchsorted(pair_colour, np.arange(int(colours.max()) + 2))
    r_all = c_all = v_all = None
    kout = None
    pos = 0
    for colour in range(int(colours.max()) + 1):
        lo, hi = bounds[colour], bounds[colour + 1]
        if lo == hi:
            continue
        mask = (colours == colour).reshape(w.shape[1:])
        r, c = rows[lo:hi], cols[lo:hi]
        for comp in range(nvar):
            wc = w.astype(complex)
            wc[comp][mask] += 1j * step
            out = np.imag(fun(wc)) / step
            if kout is None:
                kout = out.shape[0]
                size = rows.size * nvar * kout
                big = max(kout * pattern.shape[0], nvar * n_cells, size)
                index = np.int32 if big < np.iinfo(np.int32).max else np.int64
                r_all, c_all = np.empty(size, dtype=index), np.empty(size, dtype=index)
                v_all = np.empty(size)
            out = out.reshape(kout, -1)
            k = r.size
            for comp_out in range(kout):
                r_all[pos : pos + k] = kout * r + comp_out
                c_all[pos : pos + k] = nvar * c + comp
                v_all[pos : pos + k] = out[comp_out, r]
                pos += k
    assert kout is not None and pos == r_all.size
    n_rows = kout * pattern.shape[0]
    mat = sp.coo_matrix((v_all, (r_all, c_all)), shape=(n_rows, nvar * n_cells))
    del r_all, c_all, v_all
    return mat.tocsr()
