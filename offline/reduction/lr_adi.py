"""Low-rank factors of the Gramians of a sparse descriptor system: the LR-ADI iteration.

``A P E^T + E P A^T + B B^T = 0`` is solved for ``P ~ Z Z^T`` without forming an n x n matrix
(and the observability equation on ``(A^T, E^T, C^T)``).

**Low-rank ADI** (Li-White 2002, Penzl 2000; generalized and with real arithmetic
for complex pairs as in Benner, Kuerschner, Saak 2013, *Efficient handling of
complex shift parameters in the low-rank ADI method*, Alg. 4).  With shifts
``p_k`` in the open left half-plane, ``W_0 = B``::

    V_k = (A + p_k E)^{-1} W_{k-1}
    real p_k:    Z <- [Z, sqrt(-2 p_k) V_k],          W_k = W_{k-1} - 2 p_k E V_k
    pair p, p̄:  g = 2 sqrt(-Re p), d = Re p / Im p,  U = Re V + d Im V,
                 Z <- [Z, g U, g sqrt(d^2 + 1) Im V],  W_{k+1} = W_{k-1} + g^2 E U

The residual of the Lyapunov equation is exactly ``W_k W_k^T``; the iteration
stops when ``||W_k^T W_k||_2 <= tol ||B^T B||_2`` (only ``m x m`` work).  A complex
pair costs one complex factorisation and one complex solve and advances two steps,
so ``Z`` stays real.  The observability equation is the same iteration on
``(A^T, E^T, C^T)``: ``(A^T + p E^T) = (A + p E)^T``, so it solves with the
*transposed* factors of the same LU.

**Shifts.**  The default are the self-generating *projection shifts* (Benner,
Kuerschner, Saak 2014, ETNA 43): the Ritz values of the pencil projected onto the
span of the columns that the previous batch of shifts added to ``Z`` (those of the
last use of each shift; the first batch: the span of ``B`` and ``C^T``).  Ritz values in the right half-plane are
mirrored (and an accurate one, small Ritz residual, is reported as an unstable
eigenvalue).  From the candidates, Penzl's greedy min-max rule picks at most
``num_shifts``: each next shift is the candidate where the ADI rational function
of all distinct shifts used so far is largest.  They adapt to the part of the
spectrum the right-hand sides excite and converged robustly on the CFD fluid
operator (eigenvalues from -4 to -1e5 with large imaginary parts), where Penzl's
heuristic (``shifts="penzl"``: Ritz values of ``E^{-1}A`` and ``A^{-1}E`` from a few
Arnoldi steps, min-max selection, used cyclically) converges more slowly, since
Arnoldi's Ritz values sit at the two ends of the spectrum.  Explicit shifts
(closed under conjugation, ``Re p < 0``) are used cyclically.  When both Gramians
are wanted (:func:`lr_adi_gramians`) they run in lockstep on the same shifts,
generated from the columns of both, so that every factorisation serves both.

**Shift reuse.**  A projection shift is applied several times in a row with the
same factorisation (a zero of higher multiplicity of the rational function):
``shift_reuse`` times (default 8; stopping early if the residual grows tenfold).
A repeated shift reduces the residual less than a new one, but on the fluid model
an LU costs ~15 solves: reuse 8 cut the factorisations from ~160 to ~30 and the ADI
time by 4x for ~30 % more steps (reuse 4, 6, 12, 16 were slower).  The default is a
fixed number so that results do not depend on timings; ``shift_reuse=None`` adapts
it to the measured cost, ``round(t_factor / t_step)`` uses (at most 8).

**Stopping.**  ``||W^T W||_2 <= tol ||B^T B||_2`` (default ``tol = 1e-10``); a residual
above ``divergence`` (1e10) times the initial one, or a singular ``A + p E``, raises
:class:`UnstableSystemError`; ``max_iter`` steps without convergence raise
:class:`ADIConvergenceError`.

**Column compression.**  At the end ``Z`` is replaced by ``Z Y_r`` from the
eigendecomposition ``Z^T Z = Y S^2 Y^T`` (the SVD of ``Z`` through its Gram matrix),
keeping ``s_i^2 > compress_tol s_1^2`` (default ``compress_tol = 1e-3 tol``): ``Z Z^T``
changes by at most ``compress_tol ||Z Z^T||_2`` plus ``eps ||Z||^2`` roundoff, which
is why the Gram matrix (a tenth of a pivoted QR's cost) is accurate enough.  The
right-hand side is likewise replaced by a full-rank factor with the same ``B B^T``
(zero or dependent columns removed).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.reduction.errors import ADIConvergenceError, UnstableSystemError
from offline.reduction.shifted_solver import ShiftedSolver
from rompc_core.systems import SystemShapeError

_EPS = np.finfo(float).eps


def _as_block(name: str, mat, n: int) -> np.ndarray:
    out = np.asarray(mat.toarray() if sp.issparse(mat) else mat, dtype=float)
    if out.ndim == 1:
        out = out.reshape(-1, 1)
    if out.ndim != 2 or out.shape[0] != n:
        raise SystemShapeError(f"{name} must have {n} rows (n x m), got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} has non-finite entries")
    return out


def _range_factor(B: np.ndarray) -> np.ndarray:
    """A full-column-rank ``F`` with ``F F^T = B B^T`` (drops zero/dependent columns)."""
    if B.shape[1] == 0 or not np.any(B):
        return np.zeros((B.shape[0], 0))
    u, s, _ = sla.svd(B, full_matrices=False)
    keep = s > s[0] * max(B.shape) * _EPS
    return u[:, keep] * s[keep]


def compress_columns(Z: np.ndarray, compress_tol: float) -> np.ndarray:
    """``Z_c`` with ``||Z Z^T - Z_c Z_c^T||_2 <= compress_tol ||Z Z^T||_2`` (+ roundoff).

    From the eigendecomposition ``Z^T Z = Y S^2 Y^T``: ``Z_c = Z Y_r`` keeps the
    ``s_i^2 > compress_tol s_1^2``.  The Gram matrix resolves ``s_i^2`` to ``eps s_1^2``,
    ample for ``compress_tol >= 1e-14``, at a fraction of a pivoted QR's cost.
    """
    if Z.shape[1] == 0:
        return Z
    s2, y = np.linalg.eigh(Z.T @ Z)
    keep = s2 > max(compress_tol, 10 * _EPS) * s2[-1] if s2[-1] > 0 else np.zeros(s2.size, bool)
    zc = Z @ y[:, keep][:, ::-1]
    return zc


# ----------------------------------------------------------------------- shifts


def _representatives(values: np.ndarray, mirror: bool = True) -> np.ndarray:
    """Stable shifts from Ritz values: finite, mirrored into Re < 0, one per conjugate pair."""
    v = np.asarray(values, dtype=complex)
    v = v[np.isfinite(v)]
    if mirror:
        v = -np.abs(v.real) + 1j * v.imag
    v = v[v.real < 0]
    mag = np.abs(v)
    v = np.where(np.abs(v.imag) <= 1e-8 * mag, v.real + 0j, v)
    v = v[v.imag >= 0]
    if v.size == 0:
        return v
    v = v[np.argsort(np.abs(v))]
    keep = [v[0]]
    for z in v[1:]:
        if abs(z - keep[-1]) > 1e-10 * abs(z):
            keep.append(z)
    return np.array(keep)


def _log_rational(shifts, t: np.ndarray) -> np.ndarray:
    """``log |prod_j (t - conj p_j)/(t + p_j)|`` over the shifts and their conjugates."""
    val = np.zeros(t.shape)
    for p in shifts:
        val += np.log(np.abs((t - np.conj(p)) / (t + p)))
        if p.imag != 0.0:
            val += np.log(np.abs((t - p) / (t + np.conj(p))))
    return val


def _minmax_select(cands: np.ndarray, num: int, previous: Sequence[complex] = ()) -> np.ndarray:
    """Penzl's greedy min-max choice of ``num`` shifts among candidate representatives.

    Without ``previous`` shifts the first is the candidate whose rational function is
    smallest on the candidate set; every next one is the candidate where the rational
    function of the shifts so far (``previous`` included) is largest.
    """
    if cands.size <= num and not len(previous):
        return cands
    full = np.concatenate([cands, np.conj(cands[cands.imag > 0])])
    with np.errstate(divide="ignore"):
        logr = _log_rational(previous, full)
        chosen: list[complex] = []
        if not len(previous):
            first = int(np.argmin([_log_rational([p], full).max() for p in cands]))
            chosen.append(cands[first])
            logr = logr + _log_rational(chosen, full)
        while len(chosen) < min(num, cands.size):
            t = full[int(np.argmax(logr))]
            t = np.conj(t) if t.imag < 0 else t
            if any(abs(t - c) <= 1e-12 * abs(t) for c in chosen):
                break
            chosen.append(t)
            logr = logr + _log_rational([t], full)
    return np.array(chosen)


def _arnoldi_ritz(op, v0: np.ndarray, steps: int) -> np.ndarray:
    """Ritz values of ``op`` after ``steps`` Arnoldi steps (classical Gram-Schmidt, twice)."""
    n = v0.size
    steps = min(steps, n)
    q = np.zeros((n, steps + 1))
    h = np.zeros((steps + 1, steps))
    q[:, 0] = v0 / np.linalg.norm(v0)
    k = steps
    for j in range(steps):
        w = op(q[:, j])
        for _ in range(2):
            c = q[:, : j + 1].T @ w
            w = w - q[:, : j + 1] @ c
            h[: j + 1, j] += c
        h[j + 1, j] = np.linalg.norm(w)
        if h[j + 1, j] <= 1e-12 * np.linalg.norm(h[: j + 2, j]):
            k = j + 1
            break
        q[:, j + 1] = w / h[j + 1, j]
    return np.linalg.eigvals(h[:k, :k])


def penzl_shifts(
    A,
    E=None,
    num: int = 12,
    kp: int = 30,
    km: int = 20,
    solver: ShiftedSolver | None = None,
    v0: np.ndarray | None = None,
) -> np.ndarray:
    """Penzl's heuristic shifts: min-max selection among Ritz values of ``E^{-1}A`` (``kp``
    Arnoldi steps) and the inverses of those of ``A^{-1}E`` (``km`` steps).

    Returns one representative per conjugate pair (Im >= 0), all with Re < 0.
    """
    solver = solver or ShiftedSolver(A, E)
    n = solver.n
    v = np.ones(n) if v0 is None else np.asarray(v0, float).ravel()
    if v.size != n:
        raise SystemShapeError(f"v0 must have {n} entries, got {v.size}")
    e_lu = spla.splu(solver.E.tocsc())
    ritz_p = _arnoldi_ritz(lambda x: e_lu.solve(solver.A @ x), v, kp) if kp > 0 else []
    ritz_m = _arnoldi_ritz(lambda x: solver.solve(0.0, solver.E @ x), v, km) if km > 0 else []
    solver.release(0.0)
    ritz_m = np.asarray(ritz_m, complex)
    ritz_m = 1.0 / ritz_m[np.abs(ritz_m) > 0]
    cands = _representatives(np.concatenate([np.asarray(ritz_p, complex), ritz_m]))
    if cands.size == 0:
        raise UnstableSystemError("no stable Ritz values: the pencil (A, E) looks unstable")
    return _minmax_select(cands, num)


def _projection_shifts(
    solver: ShiftedSolver,
    blocks: Sequence[np.ndarray],
    num: int,
    previous: Sequence[complex] = (),
    unstable_tol: float = 1e-10,
) -> np.ndarray:
    """Ritz values of ``(A, E)`` on the span of ``blocks`` (BKS 2014), at most ``num``."""
    cols = np.hstack([b for b in blocks if b.size])
    norms = np.linalg.norm(cols, axis=0)
    cols = cols[:, norms > 0] / norms[norms > 0]
    q, r = sla.qr(cols, mode="economic")
    ur, sr, _ = sla.svd(r)
    u = q @ ur[:, sr > 1e-10 * sr[0]]
    au, eu = solver.A @ u, solver.E @ u
    theta, s = sla.eig(u.T @ au, u.T @ eu)
    for k in np.flatnonzero(np.isfinite(theta) & (theta.real > 0)):
        y_a, y_e = au @ s[:, k], eu @ s[:, k]
        res = np.linalg.norm(y_a - theta[k] * y_e)
        if res <= unstable_tol * (np.linalg.norm(y_a) + abs(theta[k]) * np.linalg.norm(y_e)):
            raise UnstableSystemError(
                f"the pencil (A, E) has the eigenvalue {theta[k]:.6g} in the right half-plane "
                f"(Ritz residual {res:.1e}); balanced truncation needs a stable system "
                "(offline.reduction.balanced_truncation_keeping_unstable keeps it exactly)",
                eigenvalue=complex(theta[k]),
            )
    cands = _representatives(theta)
    if cands.size == 0:
        raise UnstableSystemError("no stable Ritz values: the pencil (A, E) looks unstable")
    return _minmax_select(cands, num, previous)


def _check_shifts(shifts) -> np.ndarray:
    p = np.atleast_1d(np.asarray(shifts, dtype=complex))
    if p.ndim != 1 or p.size == 0:
        raise ValueError("shifts must be a non-empty 1-D sequence of numbers")
    if not np.all(np.isfinite(p)) or np.any(p.real >= 0):
        raise ValueError(f"shifts must all have Re(p) < 0, got {p[~(p.real < 0)][:3]}")
    for z in p[p.imag != 0]:
        if not np.any(np.isclose(p, np.conj(z), rtol=1e-12, atol=0)):
            raise ValueError(f"shifts must be closed under conjugation: {z} has no partner")
    return _representatives(p, mirror=False)


# ---------------------------------------------------------------------- LR-ADI


@dataclass
class LowRankGramian:
    """``X ~ Z Z^T`` from low-rank ADI, with what the user needs to judge it."""

    Z: np.ndarray
    residual: float  # final ||W^T W||_2 / ||B^T B||_2
    residual_history: np.ndarray  # after every step (a complex pair counts twice)
    iterations: int
    shifts: np.ndarray  # shift of every use, in order (a pair listed once, as Im > 0)
    columns_before_compression: int
    seconds: float = 0.0

    @property
    def rank(self) -> int:
        return int(self.Z.shape[1])


@dataclass
class _Equation:
    F: np.ndarray
    trans: bool
    W: np.ndarray = field(init=False)
    cols: list = field(default_factory=list)
    batch: dict = field(default_factory=dict)  # shift -> columns of its last use
    history: list = field(default_factory=list)
    shifts: list = field(default_factory=list)
    iterations: int = 0
    converged: bool = False
    seconds: float = 0.0

    def __post_init__(self) -> None:
        self.W = self.F.copy()
        self.norm2 = float(np.linalg.norm(self.F, 2) ** 2) if self.F.size else 0.0
        self.converged = self.F.shape[1] == 0


def _adi_step(solver: ShiftedSolver, eq: _Equation, p: complex) -> None:
    v = solver.solve(p, eq.W, trans=eq.trans)
    if p.imag == 0.0:
        pr = p.real
        v = v.real
        eq.W = eq.W - 2.0 * pr * solver.apply_e(v, eq.trans)
        new = [np.sqrt(-2.0 * pr) * v]
        eq.iterations += 1
    else:
        g = 2.0 * np.sqrt(-p.real)
        d = p.real / p.imag
        vr = v.real + d * v.imag
        eq.W = eq.W + g**2 * solver.apply_e(vr, eq.trans)
        new = [g * vr, g * np.sqrt(d * d + 1.0) * v.imag]
        eq.iterations += 2
    eq.cols.extend(new)
    eq.batch[p] = new
    eq.shifts.append(p)


_MAX_REUSE = 8
DEFAULT_SHIFT_REUSE = 8
_REUSE_STOP = 10.0


def _reuse_limit(shift_reuse: int | None, t_factor: float, t_step: float) -> int:
    """How many times in a row a projection shift is used (one factorisation)."""
    if shift_reuse is not None:
        return shift_reuse
    if t_step <= 0:
        return 1
    return int(min(_MAX_REUSE, max(1, round(t_factor / t_step))))


def _growing_mode(solver: ShiftedSolver, eq: _Equation, p: complex) -> complex | None:
    """The rightmost Ritz value of ``(A, E)`` on ``span{R, (A + p E)^{-1} E R}`` for a
    diverged ADI residual ``R`` (which the growing mode dominates: two blocks hold a
    complex pair), or None if it is not in Re > 0."""
    w = eq.W
    if w.size == 0 or not np.all(np.isfinite(w)):
        return None
    nxt = solver.solve(p, solver.apply_e(w, eq.trans), trans=eq.trans)
    q, _ = np.linalg.qr(np.hstack([w, nxt]))
    a = solver.A.T if eq.trans else solver.A
    e = solver.E.T if eq.trans else solver.E
    theta = sla.eigvals(q.conj().T @ (a @ q), q.conj().T @ (e @ q))
    theta = theta[np.isfinite(theta)]
    if theta.size == 0 or theta.real.max() <= 0:
        return None
    return complex(theta[np.argmax(theta.real)])


def _adi_use(
    solver: ShiftedSolver,
    active: list[_Equation],
    p: complex,
    tol: float,
    max_iter: int,
    divergence: float,
) -> float:
    """One ADI step with shift ``p`` for every unconverged equation; the worst ratio
    of new to old residual."""
    worst = 0.0
    for eq in active:
        if eq.converged:
            continue
        before = eq.history[-1] if eq.history else 1.0
        _adi_step(solver, eq, p)
        res = float(np.linalg.norm(eq.W, 2) ** 2) / eq.norm2
        eq.history.append(res)
        worst = max(worst, res / before)
        if not np.isfinite(res) or res > divergence:
            lam = _growing_mode(solver, eq, p)
            raise UnstableSystemError(
                f"low-rank ADI diverged (relative residual {res:.3g} after "
                f"{eq.iterations} steps): the pencil (A, E) is probably not stable"
                + ("" if lam is None else f"; the residual grows along the eigenvalue {lam:.6g}"),
                eigenvalue=lam,
            )
        if res <= tol:
            eq.converged = True
        elif eq.iterations >= max_iter:
            raise ADIConvergenceError(
                f"low-rank ADI did not converge in max_iter={max_iter} steps "
                f"(relative residual {res:.3g} > tol={tol:g}); the system may be "
                "unstable or nearly so, or more steps/other shifts are needed"
            )
    return worst


def _run_adi(
    solver: ShiftedSolver,
    eqs: list[_Equation],
    shifts,
    tol: float,
    max_iter: int,
    num_shifts: int,
    compress_tol: float | None,
    divergence: float,
    shift_reuse: int | None,
) -> list[LowRankGramian]:
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise ValueError(f"max_iter must be a positive integer, got {max_iter!r}")
    if not (isinstance(num_shifts, (int, np.integer)) and num_shifts >= 1):
        raise ValueError(f"num_shifts must be a positive integer, got {num_shifts!r}")
    if shift_reuse is not None and not (
        isinstance(shift_reuse, (int, np.integer)) and shift_reuse >= 1
    ):
        raise ValueError(f"shift_reuse must be None or a positive integer, got {shift_reuse!r}")
    ctol = tol * 1e-3 if compress_tol is None else compress_tol
    if not 0 <= ctol < 1:
        raise ValueError(f"compress_tol must be in [0, 1), got {ctol}")
    t0 = time.perf_counter()
    if isinstance(shifts, str) and shifts == "penzl":
        batch, cyclic = penzl_shifts(solver.A, solver.E, num=num_shifts, solver=solver), True
    elif shifts is None or (isinstance(shifts, str) and shifts == "projection"):
        batch, cyclic = None, False
    elif isinstance(shifts, str):
        raise ValueError(f"shifts must be None, 'projection', 'penzl' or numbers, got {shifts!r}")
    else:
        batch, cyclic = _check_shifts(shifts), True
    if batch is None and not all(eq.converged for eq in eqs):
        batch = _projection_shifts(solver, [eq.F for eq in eqs if not eq.converged], num_shifts)
    while not all(eq.converged for eq in eqs):
        active = [eq for eq in eqs if not eq.converged]
        for eq in active:
            eq.batch = {}
        for p in batch:
            p = complex(p)
            f0, ts = solver.factor_seconds, time.perf_counter()
            worst = _adi_use(solver, active, p, tol, max_iter, divergence)
            t_factor = solver.factor_seconds - f0
            t_step = time.perf_counter() - ts - t_factor
            limit = 1 if cyclic else _reuse_limit(shift_reuse, t_factor, t_step)
            for _ in range(limit - 1):
                if worst > _REUSE_STOP or all(eq.converged for eq in active):
                    break  # the residual grew markedly: move on to the next shift
                worst = _adi_use(solver, active, p, tol, max_iter, divergence)
            if not cyclic:
                solver.release(p)
            if all(eq.converged for eq in active):
                break
        if not cyclic and not all(eq.converged for eq in eqs):
            live = [eq for eq in eqs if not eq.converged]
            blocks = [np.column_stack([c for cs in eq.batch.values() for c in cs]) for eq in live]
            used = list(dict.fromkeys(max((eq.shifts for eq in live), key=len)))
            batch = _projection_shifts(solver, blocks, num_shifts, used)
    elapsed = time.perf_counter() - t0
    out = []
    for eq in eqs:
        z = np.column_stack(eq.cols) if eq.cols else np.zeros((solver.n, 0))
        out.append(
            LowRankGramian(
                Z=compress_columns(z, ctol),
                residual=eq.history[-1] if eq.history else 0.0,
                residual_history=np.array(eq.history),
                iterations=eq.iterations,
                shifts=np.array(eq.shifts, dtype=complex),
                columns_before_compression=int(z.shape[1]),
                seconds=elapsed,
            )
        )
    return out


def lr_adi_result(
    A,
    E,
    B,
    shifts=None,
    tol: float = 1e-10,
    max_iter: int = 1000,
    *,
    num_shifts: int = 8,
    compress_tol: float | None = None,
    solver: ShiftedSolver | None = None,
    trans: bool = False,
    divergence: float = 1e10,
    shift_reuse: int | None = DEFAULT_SHIFT_REUSE,
) -> LowRankGramian:
    """Like :func:`lr_adi`, with the residual history, iterations and shifts.

    ``trans=True`` solves the transposed equation ``A^T X E + E^T X A + B B^T = 0``
    with the factors of ``A + p E`` (what the observability Gramian needs).
    """
    solver = solver or ShiftedSolver(A, E)
    F = _range_factor(_as_block("B", B, solver.n))
    eq = _Equation(F, trans)
    return _run_adi(
        solver, [eq], shifts, tol, max_iter, num_shifts, compress_tol, divergence, shift_reuse
    )[0]


def lr_adi(
    A,
    E,
    B,
    shifts=None,
    tol: float = 1e-10,
    max_iter: int = 1000,
    *,
    num_shifts: int = 8,
    compress_tol: float | None = None,
    solver: ShiftedSolver | None = None,
    divergence: float = 1e10,
    shift_reuse: int | None = DEFAULT_SHIFT_REUSE,
) -> np.ndarray:
    """Real low-rank factor ``Z`` (n x k) with ``Z Z^T ~ X``, ``A X E^T + E X A^T + B B^T = 0``.

    ``(A, E)`` sparse, stable, ``E`` nonsingular (``None``: identity).  ``shifts``:
    ``None``/``"projection"`` (self-generating projection shifts), ``"penzl"``, or
    explicit shifts (Re < 0, closed under conjugation, used cyclically).  Stops when
    ``||W^T W|| <= tol ||B^T B||`` (W the residual factor); at most ``num_shifts``
    factorisations per projection batch, each projection shift used ``shift_reuse``
    times in a row (``None``: by the measured cost; see the module docstring); ``Z``
    column-compressed with ``compress_tol`` (default ``1e-3 tol``).  ``solver``: a
    :class:`ShiftedSolver` of the same ``(A, E)`` whose ordering and factors to reuse.
    Raises :class:`UnstableSystemError` when ADI diverges or the Ritz values show an
    unstable eigenvalue, :class:`ADIConvergenceError` after ``max_iter`` steps.
    """
    return lr_adi_result(
        A,
        E,
        B,
        shifts,
        tol,
        max_iter,
        num_shifts=num_shifts,
        compress_tol=compress_tol,
        solver=solver,
        divergence=divergence,
        shift_reuse=shift_reuse,
    ).Z


def lr_adi_gramians(
    A,
    E,
    B,
    C,
    shifts=None,
    tol: float = 1e-10,
    max_iter: int = 1000,
    *,
    num_shifts: int = 8,
    compress_tol: float | None = None,
    solver: ShiftedSolver | None = None,
    divergence: float = 1e10,
    shift_reuse: int | None = DEFAULT_SHIFT_REUSE,
) -> tuple[LowRankGramian, LowRankGramian]:
    """Controllability (``A, E, B``) and observability (``A^T, E^T, C^T``) factors in
    lockstep: same shifts, one factorisation of ``A + p E`` per shift for both."""
    solver = solver or ShiftedSolver(A, E)
    n = solver.n
    cmat = np.asarray(C.toarray() if sp.issparse(C) else C, dtype=float)
    if cmat.ndim == 1:
        cmat = cmat.reshape(1, -1)
    if cmat.ndim != 2 or cmat.shape[1] != n:
        raise SystemShapeError(f"C must have {n} columns (p x n), got shape {cmat.shape}")
    eqs = [
        _Equation(_range_factor(_as_block("B", B, n)), trans=False),
        _Equation(_range_factor(cmat.T), trans=True),
    ]
    gc, go = _run_adi(
        solver,
        eqs,
        shifts,
        tol,
        max_iter,
        num_shifts,
        compress_tol,
        divergence,
        shift_reuse,
    )
    return gc, go
