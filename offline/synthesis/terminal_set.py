"""Terminal ingredients of the ROMPC QP (paper IV.B, eq. 14, ref. [10]): P, K_t and X_f.

``P`` is the solution of the discrete Riccati equation of the ZOH ROM with the stage
weights Q, R, and ``K_t`` the matching LQR gain (``u = K_t x``).  ``X_f`` is the
maximal positively invariant set of ``x+ = A_K x``, ``A_K = A + B K_t``, inside the
(tightened) state and input constraints ``H x <= h``, ``F u <= f`` (Gilbert & Tan,
IEEE TAC 36, 1991)::

    O_0 = {x : G x <= g},  G = [H; F K_t],  g = [h; f]
    O_k = O_{k-1}  intersected with  {x : G A_K^k x <= g}

stopping at the first k with ``O_k = O_{k-1}`` (then ``O_inf = O_{k-1}``).

Method (what makes it terminate, and fast)
------------------------------------------
1. **Dead rows stay dead.**  If row i of step k, ``G_i A_K^k x <= g_i``, is implied by
   ``O_{k-1}``, then row i of every later step j > k is implied by ``O_{j-1}``: for
   ``x in O_{j-1}`` the point ``A_K^(j-k) x`` lies in ``O_{k-1}``.  So only the rows
   whose previous shift was *not* redundant are tested again, and the recursion stops
   when no such "live" row is left.  On the 26-state ROM typically 2-6 of the 16 rows
   stay live for more than ten steps; the LP count is ~ the sum of live rows, a
   few hundred instead of 16 x steps.
2. **No artificial bounding box.**  Each redundancy test is the LP
   ``max c.x s.t. x in O_{k-1}`` without variable bounds; "unbounded" means "not
   redundant".  The earlier implementation boxed x to ``|x_i| <= 1e6`` and declared a
   row non-redundant whenever the maximiser touched the box.  ``A_K`` of the ROM has
   ~18 eigenvalues at round-off level (the fast fluid modes), so every ``O_k`` is
   (nearly) a cylinder along directions the rows hardly see; simplex vertices then
   sat on the box, every row looked non-redundant and the recursion could never
   terminate.  (X_f itself reaches |x| ~ 1e8 along those directions.)
3. Rows are scaled to unit norm; the LPs (HiGHS dual simplex through
   ``scipy.optimize.linprog`` with primal/dual feasibility tolerances 1e-9, HiGHS'
   defaults and then its interior point only if that fails) stay small because only
   non-redundant rows are ever added, each tested against ``O_{k-1}`` alone (not the
   other rows of its own step).  A row counts as redundant when its maximum over the
   set is at most ``rhs + tol`` (``tol`` = 1e-10 by default, on unit rows).

After termination the rows are pruned of redundancy (one LP per row against the rows
still kept), and a **certificate** is computed by LP: the invariance slack
``max_i [max_{x in X_f} G_f,i A_K x - g_f,i]`` and the admissibility slack
``max_j [max_{x in X_f} G_j x - g_j]`` (both on unit rows; <= 0 up to LP accuracy
means ``A_K X_f`` is inside ``X_f`` and ``X_f`` is inside the constraints).

Cost, measured on the 26-state ROM (dt = 0.05 s, slowest pole of A_K at |z| = 0.991)
with 60 % of the paper V bounds on this 2-core machine: O_51 = O_50, 198 recursion
LPs (16 of them unbounded at k = 1; 6 rows live at k = 10, 2 from k = 20 to 50),
198 pruning LPs (8 rows removed: 190 rows remain), 206 certificate LPs; about 1.2 s
+ 1.5 s + 1.6 s = 4.3 s in all, invariance slack 2e-10, admissibility slack 1e-11.
The earlier version did not finish 60 steps in 17 s (every LP "hit the box").  With
these numbers the LP pre-screening and warm-started HiGHS calls considered for speed
were not needed; the recursion is no longer the expensive part.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

from offline.synthesis.gains import dlqr

log = logging.getLogger(__name__)

LP_TOL = 1e-9
# certificate LPs whose warm-started value comes this close to the bound are solved anew
# (default bundle: the warm-started certificate alone gave an invariance slack of 4.8e-8)
CERTIFY_NEAR = 1e-6
LP_OPTIONS = {"primal_feasibility_tolerance": LP_TOL, "dual_feasibility_tolerance": LP_TOL}
# tight dual simplex first; HiGHS' defaults (1e-7) and its interior point only if that fails
LP_ATTEMPTS = (("highs-ds", LP_OPTIONS), ("highs-ds", {}), ("highs-ipm", {}))


class TerminalSetError(RuntimeError):
    """The invariant-set recursion did not terminate, or an LP of it failed."""


@dataclass
class TerminalSet:
    """``X_f = {x : G x <= g}`` (unit-norm rows) and how it was obtained."""

    G: np.ndarray  # rows of X_f = {x : G x <= g}
    g: np.ndarray
    iterations: int  # k at which O_k = O_{k-1} was found
    rows_before_pruning: int
    lp_count: int = 0
    invariance_slack: float = np.nan  # max_i max_{x in X_f} (G A_K x - g)_i
    admissibility_slack: float = np.nan  # max_j max_{x in X_f} (G_0 x - g_0)_j

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Membership of points x (n,) or (k, n)."""
        x = np.atleast_2d(x)
        return np.all(x @ self.G.T <= self.g + tol, axis=1)


@dataclass
class TerminalIngredients:
    """LQR terminal cost ``||x||_P^2``, terminal law ``u = K_t x`` and ``X_f`` (eq. 14)."""

    P: np.ndarray
    K_t: np.ndarray
    terminal_set: TerminalSet
    seconds: float

    @property
    def certificate_slack(self) -> float:
        """Worst invariance / admissibility slack of the final LP certificate."""
        return max(self.terminal_set.invariance_slack, self.terminal_set.admissibility_slack)


def _max_over(c: np.ndarray, a_ub: np.ndarray, b_ub: np.ndarray) -> tuple[float, np.ndarray | None]:
    """``(max c.x s.t. a_ub x <= b_ub, maximiser)``; ``(inf, None)`` if unbounded."""
    res = None
    for method, options in LP_ATTEMPTS:
        res = linprog(-c, A_ub=a_ub, b_ub=b_ub, bounds=(None, None), method=method, options=options)
        if res.status == 0:
            return float(-res.fun), res.x
        if res.status == 3:
            return np.inf, None
        if res.status == 2:
            raise TerminalSetError("the constraint polytope is empty (LP infeasible)")
    raise TerminalSetError(
        f"LP failed in the terminal-set computation (status {res.status}): {res.message}"
    )


class _Polytope:
    """``max c.x`` over ``{x : A x <= b}`` (x free) as one HiGHS model that keeps its
    basis: rows are appended (the recursion), bounds changed (pruning) and objectives
    changed (every test), each LP starting from the last basis.  Measured on the default
    bundle with the rows between samples (1,134 rows in the end, about 3,400 LPs, one
    run each at load about 2): 129 s with a fresh ``scipy.optimize.linprog`` per LP,
    which rebuilds the model each time, 22 s here; the certificate then solves every
    row that comes within ``CERTIFY_NEAR`` of its bound again with a fresh model (the
    warm-started values alone certified invariance to 4.8e-8 only, the fresh ones to
    3e-14), 46 s in all.  HiGHS's presolve stays on: without it
    the 26-state ROM of the tests (whose X_f reaches 1e8 along weakly observed fluid
    modes) got an invariance certificate of 1e-2 instead of 2e-10 with a multi-threaded
    BLAS's K_t.  Anything but an optimum or unboundedness is re-solved by
    :func:`_max_over`."""

    def __init__(self, n: int) -> None:
        import highspy

        self._hs = highspy
        self.n = n
        self.h = highspy.Highs()
        for name, value in (
            ("output_flag", False),
            ("threads", 1),
            ("primal_feasibility_tolerance", LP_TOL),
            ("dual_feasibility_tolerance", LP_TOL),
        ):
            self.h.setOptionValue(name, value)
        inf = highspy.kHighsInf
        self.h.addCols(n, np.zeros(n), np.full(n, -inf), np.full(n, inf), 0, [], [], [])
        self.h.changeObjectiveSense(highspy.ObjSense.kMaximize)
        self._idx = np.arange(n, dtype=np.int32)
        self.a = np.zeros((0, n))
        self.b = np.zeros(0)

    def add_rows(self, a: np.ndarray, b: np.ndarray) -> None:
        a, b = np.atleast_2d(a), np.ravel(b)
        k = a.shape[0]
        if not k:
            return
        starts = np.arange(0, k * self.n, self.n, dtype=np.int32)
        index = np.tile(self._idx, k)
        self.h.addRows(k, np.full(k, -self._hs.kHighsInf), b, k * self.n, starts, index, a.ravel())
        self.a = np.vstack([self.a, a])
        self.b = np.concatenate([self.b, b])

    def set_upper(self, i: int, value: float) -> None:
        """Row ``i``'s bound (``inf``: the row is out)."""
        upper = self._hs.kHighsInf if not np.isfinite(value) else float(value)
        self.h.changeRowBounds(int(i), -self._hs.kHighsInf, upper)

    def maximise(self, c: np.ndarray) -> float:
        """``max c.x`` (``inf`` if unbounded)."""
        self.h.changeColsCost(self.n, self._idx, np.asarray(c, dtype=float))
        self.h.run()
        status = self.h.getModelStatus()
        if status == self._hs.HighsModelStatus.kOptimal:
            return float(self.h.getInfo().objective_function_value)
        if status == self._hs.HighsModelStatus.kUnbounded:
            return np.inf
        # anything else: the robust path (fresh models, other methods) on the active rows
        upper = np.array([self.h.getLp().row_upper_[i] for i in range(self.b.size)])
        keep = np.isfinite(upper) & (upper < self._hs.kHighsInf)
        value, _ = _max_over(c, self.a[keep], upper[keep])
        self.h.clearSolver()
        return value


def _normalise(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit-norm rows; zero rows (``0 <= b`` with ``b > 0``) are dropped."""
    scale = np.linalg.norm(a, axis=1)
    keep = scale > 0.0
    return a[keep] / scale[keep, None], b[keep] / scale[keep]


def maximal_invariant_set(
    a_cl: np.ndarray,
    g_rows: np.ndarray,
    g_rhs: np.ndarray,
    max_iter: int = 1000,
    tol: float = 1e-10,
) -> TerminalSet:
    """Maximal positively invariant subset of ``{G x <= g}`` under ``x+ = a_cl x``.

    Gilbert-Tan recursion with dead-row elimination (module docstring); the result is
    pruned and carries the LP certificate (``invariance_slack``, ``admissibility_slack``).
    """
    a_cl = np.asarray(a_cl, float)
    g_rows = np.atleast_2d(np.asarray(g_rows, float))
    g_rhs = np.asarray(g_rhs, float).ravel()
    n = a_cl.shape[0]
    if a_cl.shape != (n, n) or g_rows.shape != (g_rhs.size, n):
        raise ValueError(
            f"maximal_invariant_set: a_cl must be square (got {a_cl.shape}) and g_rows "
            f"({g_rows.shape}) must be (len(g_rhs), {n}) = ({g_rhs.size}, {n})"
        )
    if not (np.all(np.isfinite(a_cl)) and np.all(np.isfinite(g_rows))):
        raise ValueError("maximal_invariant_set: a_cl and g_rows must be finite")
    if np.max(np.abs(np.linalg.eigvals(a_cl))) >= 1.0:
        raise TerminalSetError("terminal closed loop A + B K_t is not Schur stable")
    if np.any(g_rhs <= 0.0):
        raise TerminalSetError("the constraint set must contain the origin in its interior")
    base, rhs = _normalise(g_rows, g_rhs)
    # rows of O_{k-1} (only non-redundant ones are ever added)
    set_rows, set_rhs = base.copy(), rhs.copy()
    poly = _Polytope(n)
    poly.add_rows(set_rows, set_rhs)
    live = np.arange(base.shape[0])
    power = np.eye(n)
    lp_count = 0
    for k in range(1, max_iter + 1):
        power = power @ a_cl
        new, new_rhs = base[live] @ power, rhs[live]
        scale = np.linalg.norm(new, axis=1)
        # a row that vanished (0 <= rhs) is redundant: the rows after it vanish too
        redundant = scale == 0.0
        for j in np.flatnonzero(~redundant):
            new[j] /= scale[j]
            new_rhs[j] /= scale[j]
            value = poly.maximise(new[j])
            lp_count += 1
            redundant[j] = value <= new_rhs[j] + tol
        if redundant.all():
            g_min, h_min, pruned_lps = _prune(set_rows, set_rhs, tol)
            inv, adm, cert_lps = invariance_certificate(a_cl, g_min, h_min, base, rhs)
            log.info(
                "terminal set: O_%d = O_%d after %d LPs, %d rows (%d before pruning), "
                "invariance slack %.2e, admissibility slack %.2e",
                k,
                k - 1,
                lp_count,
                g_min.shape[0],
                set_rows.shape[0],
                inv,
                adm,
            )
            return TerminalSet(
                g_min,
                h_min,
                k,
                set_rows.shape[0],
                lp_count=lp_count + pruned_lps + cert_lps,
                invariance_slack=inv,
                admissibility_slack=adm,
            )
        set_rows = np.vstack([set_rows, new[~redundant]])
        set_rhs = np.concatenate([set_rhs, new_rhs[~redundant]])
        poly.add_rows(new[~redundant], new_rhs[~redundant])
        live = live[~redundant]
        if k % 50 == 0:
            log.info("terminal set: step %d, %d live rows, %d rows", k, live.size, set_rhs.size)
    raise TerminalSetError(
        f"terminal set not finitely determined within max_iter = {max_iter} steps "
        f"({live.size} rows still not redundant)"
    )


def _prune(a: np.ndarray, b: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Sequential redundancy removal: each row tested against the rows still kept."""
    keep = np.ones(a.shape[0], dtype=bool)
    poly = _Polytope(a.shape[1])
    poly.add_rows(a, b)
    lps = 0
    for i in range(a.shape[0]):
        keep[i] = False
        if not keep.any():
            keep[i] = True
            continue
        # the row itself, relaxed by 1, keeps the LP bounded where the others leave a
        # direction open (a maximum of b_i + 1 then means "not implied")
        poly.set_upper(i, b[i] + 1.0)
        value = poly.maximise(a[i])
        lps += 1
        keep[i] = value > b[i] + tol
        poly.set_upper(i, b[i] if keep[i] else np.inf)
    return a[keep], b[keep], lps


def prune_redundant(
    a: np.ndarray, b: np.ndarray, tol: float = 1e-9
) -> tuple[np.ndarray, np.ndarray]:
    """Remove the rows of ``a x <= b`` implied by the others (one LP per row)."""
    a_min, b_min, _ = _prune(np.asarray(a, float), np.asarray(b, float), tol)
    return a_min, b_min


def invariance_certificate(
    a_cl: np.ndarray,
    gf: np.ndarray,
    gf_rhs: np.ndarray,
    g_rows: np.ndarray | None = None,
    g_rhs: np.ndarray | None = None,
) -> tuple[float, float, int]:
    """LP certificate of ``X_f = {gf x <= gf_rhs}``: ``(invariance, admissibility, #LPs)``.

    invariance = ``max_i [max_{x in X_f} (gf A x)_i - gf_rhs_i]`` and admissibility =
    ``max_j [max_{x in X_f} g_j x - g_rhs_j]`` (rows scaled to unit norm; ``-inf``
    when no constraint rows are given).  Both <= 0 (to LP accuracy) certify that X_f
    is positively invariant under ``a_cl`` and inside ``{g x <= g_rhs}``.
    """
    lps = 0
    poly = _Polytope(gf.shape[1])
    poly.add_rows(gf, gf_rhs)

    def slack(c: np.ndarray, d: float) -> float:
        # the warm-started model first; a row it finds within CERTIFY_NEAR of its bound
        # is solved again by a fresh model (_max_over): the certificate's value is that one
        nonlocal lps
        value = poly.maximise(c)
        lps += 1
        if value - d > -CERTIFY_NEAR:
            value, _ = _max_over(c, gf, gf_rhs)
            lps += 1
        return value - d

    rows, rhs = _normalise(gf @ a_cl, gf_rhs)
    inv = max((slack(c, d) for c, d in zip(rows, rhs, strict=True)), default=-np.inf)
    adm = -np.inf
    if g_rows is not None and g_rhs is not None:
        pairs = zip(*_normalise(g_rows, g_rhs), strict=True)
        adm = max((slack(c, d) for c, d in pairs), default=-np.inf)
    return float(inv), float(adm), lps


def box_rows(bounds: np.ndarray, n: int, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``[S; -S] x <= [b; b]`` for a symmetric box on coordinates ``offset..offset+len(b)``."""
    k = bounds.size
    sel = np.zeros((k, n))
    sel[:, offset : offset + k] = np.eye(k)
    return np.vstack([sel, -sel]), np.concatenate([bounds, bounds])


def terminal_ingredients(
    ad: np.ndarray,
    bd: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    hx: np.ndarray,
    hx_rhs: np.ndarray,
    hu: np.ndarray,
    hu_rhs: np.ndarray,
    max_iter: int = 1000,
    tol: float = 1e-10,
    sub: tuple[np.ndarray, np.ndarray] | None = None,
    x_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> TerminalIngredients:
    """P, K_t (discrete LQR) and X_f inside ``{hx x <= hx_rhs} and {hu K_t x <= hu_rhs}``.

    ``x+ = ad x + bd u`` is the ZOH ROM (eq. 13); the terminal cost of eq. (14) is
    ``||x_N||_P^2`` with the DARE solution P, so that ``||A_K x||_P^2 - ||x||_P^2 =
    -(||x||_Q^2 + ||K_t x||_R^2)`` and the QP value decreases along the closed loop.
    ``sub = (A_s, B_s)`` (stacked, :meth:`rompc_core.nominal.NominalROM.
    intersample_maps`): X_f is admissible between samples as well, ``hx (A_s + B_s K_t) x
    <= hx_rhs`` for every ``s``, as the QP's rows between samples need.  ``x_rows = (G,
    g)``: further rows ``G x <= g`` that X_f lies in.  With ``sub`` they are needed: the
    ROM's fast fluid modes have decayed after one MPC step but not after one substep, and
    X_f of the sample rows alone reaches 1e8 along them, where the rows between samples
    make the LPs of the recursion fail (HiGHS status 4); the fluid box of the error
    bounds, which every nominal state obeys, bounds those directions.
    """
    t0 = time.perf_counter()
    ad, bd = np.asarray(ad, float), np.asarray(bd, float)
    n, m = bd.shape
    for name, value, shape in (
        ("ad", ad, (n, n)),
        ("q", q, (n, n)),
        ("r", r, (m, m)),
        ("hx", hx, (None, n)),
        ("hu", hu, (None, m)),
    ):
        value = np.asarray(value)
        if value.ndim != 2 or any(e is not None and e != s for e, s in zip(shape, value.shape)):
            raise ValueError(
                f"terminal_ingredients.{name} must have shape {shape}, got {value.shape}"
            )
    k_t, p = dlqr(ad, bd, np.asarray(q, float), np.asarray(r, float))
    hx = np.asarray(hx, float)
    rows = [hx, np.asarray(hu, float) @ k_t]
    rhs = [np.ravel(hx_rhs), np.ravel(hu_rhs)]
    if sub is not None:
        rows += [hx @ (a_s + b_s @ k_t) for a_s, b_s in zip(*sub, strict=True)]
        rhs += [np.ravel(hx_rhs)] * len(sub[0])
    if x_rows is not None:
        rows.append(np.asarray(x_rows[0], float))
        rhs.append(np.ravel(x_rows[1]))
    g_rows = np.vstack(rows)
    g_rhs = np.concatenate(rhs).astype(float)
    ts = maximal_invariant_set(ad + bd @ k_t, g_rows, g_rhs, max_iter=max_iter, tol=tol)
    return TerminalIngredients(
        P=0.5 * (p + p.T), K_t=k_t, terminal_set=ts, seconds=time.perf_counter() - t0
    )
