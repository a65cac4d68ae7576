"""Interior-point solver for the error-bound LPs of paper IV.E that exploits their band.

The r-part LP of :mod:`offline.synthesis.tightening` is a linear optimal-control
problem over a window of ``J`` steps,

    max  sum_t c_t . r_t     s.t.  x_{t+1} = A x_t + B u_t  (t < J - 1),  |r_t| <= b_t,

with ``r_t = (x_t, u_t)``.  A general LP code (HiGHS) does not see that its normal
equations ``A_eq D^-1 A_eq^T`` are block tridiagonal with ``n x n`` blocks: banded with
``2 n - 1`` sub-diagonals.  This module is Mehrotra's predictor-corrector method with
that matrix factorised by LAPACK's banded Cholesky (``scipy.linalg.cholesky_banded``),
``O(J n^3)`` per iteration instead of a general sparse factorisation.

Variables are scaled to the unit box (``r = b * rho``) and the dynamics rows by the
state box, so that one tolerance fits every row.  The method starts at the strictly
feasible point ``rho = 0`` with dual-feasible multipliers and keeps both feasible, so
every iterate's multipliers give a valid weak-duality bound (see
:meth:`BandedBoxLP.dual_bound`); the smallest one is returned.  Rigour therefore does
not depend on how well this solver converges, only the tightness of the bound does.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla


class BandedLPError(RuntimeError):
    """The banded interior point could not produce a usable bound."""


class BandedBoxLP:
    """``max sum_t c_t . r_t`` over trajectories of ``x+ = A x + B u`` in a box.

    ``ad`` (n, n), ``bd`` (n, m), ``r_box`` (n + m,) positive half-widths, the same at
    every step, and ``window`` J >= 2 steps.
    """

    def __init__(self, ad: np.ndarray, bd: np.ndarray, r_box: np.ndarray, window: int) -> None:
        ad = np.asarray(ad, dtype=float)
        bd = np.asarray(bd, dtype=float)
        n, m = bd.shape
        if ad.shape != (n, n):
            raise ValueError(f"BandedBoxLP.ad must have shape {(n, n)}, got {ad.shape}")
        r_box = np.asarray(r_box, dtype=float).ravel()
        if r_box.shape != (n + m,) or not np.all(np.isfinite(r_box)) or np.any(r_box <= 0):
            raise ValueError(f"BandedBoxLP.r_box must be {n + m} positive finite half-widths")
        if int(window) != window or window < 2:
            raise ValueError(f"BandedBoxLP.window must be an integer >= 2, got {window!r}")
        self.n, self.m, self.window = n, m, int(window)
        self.shape = (self.window, n + m)
        self.r_box = r_box
        bx = r_box[:n]
        # scaled rows: rho_x[t+1] - G rho[t] = 0 with G = S^-1 [A, B] diag(b)
        self.g = (np.hstack([ad, bd]) * r_box[None, :]) / bx[:, None]
        self.ad_s = self.g[:, :n]
        self._bx = bx
        n_rows = (self.window - 1) * n
        self._kd = 2 * n - 1  # sub-diagonals of the normal matrix
        # index arrays of the lower band storage ab[i - j, j] = M[i, j]
        i, j = np.tril_indices(n)
        t = np.arange(self.window - 1)[:, None]
        self._diag_rows = np.broadcast_to(i - j, (self.window - 1, i.size)).ravel()
        self._diag_cols = (t * n + j).ravel()
        self._diag_sel = (i, j)
        ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        ts = np.arange(self.window - 2)[:, None]
        self._off_rows = np.broadcast_to((n + ii - jj).ravel(), (self.window - 2, n * n)).ravel()
        self._off_cols = (ts * n + jj.ravel()).ravel()
        self._n_rows = n_rows

    # ------------------------------------------------------------- operators
    def _a(self, rho: np.ndarray) -> np.ndarray:
        """Scaled dynamics residual ``rho_x[t+1] - G rho[t]``, shape (J - 1, n)."""
        return rho[1:, : self.n] - rho[:-1] @ self.g.T

    def _at(self, y: np.ndarray) -> np.ndarray:
        """Transpose of :meth:`_a` applied to ``y`` (J - 1, n), shape (J, n + m)."""
        out = np.zeros(self.shape)
        out[:-1] -= y @ self.g
        out[1:, : self.n] += y
        return out

    def _factor(self, dinv: np.ndarray, reg: float) -> np.ndarray:
        """Banded Cholesky factor of ``A D^-1 A^T + reg I``."""
        n = self.n
        gd = self.g[None, :, :] * dinv[:-1, None, :]  # (J-1, n, n+m)
        diag = gd @ self.g.T  # (J-1, n, n)
        idx = np.arange(n)
        diag[:, idx, idx] += dinv[1:, :n] + reg
        off = -self.ad_s[None, :, :] * dinv[1:-1, None, :n]  # M[t+1, t] = -A_s D_x[t+1]
        ab = np.zeros((self._kd + 1, self._n_rows))
        ab[self._diag_rows, self._diag_cols] = diag[:, self._diag_sel[0], self._diag_sel[1]].ravel()
        ab[self._off_rows, self._off_cols] = off.reshape(self.window - 2, n * n).ravel()
        return sla.cholesky_banded(ab, lower=True, check_finite=False)

    def _direction(self, chol, dinv, rp, rd, sl, su, zl, zu, rl, ru):
        """Newton direction for complementarity targets ``rl``, ``ru`` (normal equations)."""
        h = rl / sl - ru / su - rd
        rhs = rp - self._a(dinv * h)
        dy = sla.cho_solve_banded((chol, True), rhs.ravel(), check_finite=False)
        dy = dy.reshape(self.window - 1, self.n)
        drho = dinv * (self._at(dy) + h)
        return drho, dy, (rl - zl * drho) / sl, (ru + zu * drho) / su

    # ----------------------------------------------------------------- solve
    def dual_bound(self, coeff: np.ndarray, y: np.ndarray) -> float:
        """``sum |b c + A_s^T y|``: a bound on the maximum for any ``y`` (J - 1, n)."""
        return float(np.abs(coeff * self.r_box + self._at(y)).sum())

    def multipliers(self, y: np.ndarray) -> np.ndarray:
        """``y`` of the scaled rows as multipliers of ``x_{t+1} - A x_t - B u_t = 0``."""
        return (y / self._bx).ravel()

    def maximise(
        self, coeff: np.ndarray, gap_tol: float = 1e-9, max_iter: int = 200
    ) -> tuple[float, np.ndarray, np.ndarray, dict]:
        """``(bound, r, y, info)``: the smallest dual bound over the iterates, the primal
        iterate (J, n + m), the multipliers of the unscaled rows (``multipliers``) and
        ``info`` with ``iterations``, ``gap`` (relative) and ``primal`` (its objective)."""
        coeff = np.asarray(coeff, dtype=float)
        if coeff.shape != self.shape:
            raise ValueError(f"coeff must have shape {self.shape}, got {coeff.shape}")
        if not np.all(np.isfinite(coeff)):
            raise ValueError("coeff must be finite")
        f = -(coeff * self.r_box)  # minimise f . rho
        scale = max(float(np.abs(f).max()), 1e-300)
        rho = np.zeros(self.shape)
        sl, su = np.ones(self.shape), np.ones(self.shape)  # rho + 1, 1 - rho, kept apart
        y = np.zeros((self.window - 1, self.n))
        delta = 0.1 * scale + 1e-300
        zl = np.maximum(f, 0.0) + delta
        zu = np.maximum(-f, 0.0) + delta
        best, best_y, gap, it = self.dual_bound(coeff, y), y, np.inf, 0
        n_var = 2 * rho.size
        for it in range(1, max_iter + 1):
            mu = (float(np.vdot(sl, zl)) + float(np.vdot(su, zu))) / n_var
            rp = -self._a(rho)
            rd = f - self._at(y) - zl + zu
            dinv = 1.0 / (zl / sl + zu / su)
            chol = None
            for reg in (1e-14, 1e-10, 1e-6):
                try:
                    chol = self._factor(dinv, reg * float(dinv.max()))
                    break
                except np.linalg.LinAlgError:
                    continue
            if chol is None:  # keep the best bound so far; the caller sees the gap
                break

            def direction(rl, ru, state=(chol, dinv, rp, rd, sl, su, zl, zu)):
                return self._direction(*state, rl, ru)

            # predictor (affine) step
            drho, dy, dzl, dzu = direction(-sl * zl, -su * zu)
            ap = _step(sl, drho, su, -drho)
            ad_ = _step(zl, dzl, zu, dzu)
            mu_aff = (
                float(np.vdot(sl + ap * drho, zl + ad_ * dzl))
                + float(np.vdot(su - ap * drho, zu + ad_ * dzu))
            ) / n_var
            sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            # corrector
            drho, dy, dzl, dzu = direction(
                sigma * mu - sl * zl - drho * dzl, sigma * mu - su * zu + drho * dzu
            )
            ap = min(1.0, 0.995 * _step(sl, drho, su, -drho, unit=False))
            ad_ = min(1.0, 0.995 * _step(zl, dzl, zu, dzu, unit=False))
            rho = rho + ap * drho
            sl = sl + ap * drho
            su = su - ap * drho
            y = y + ad_ * dy
            zl = zl + ad_ * dzl
            zu = zu + ad_ * dzu
            bound = self.dual_bound(coeff, y)
            gain = best - bound
            if bound < best:
                best, best_y = bound, y
            # complementarity gap (the duality gap while the residuals vanish); the
            # bound itself must also have stopped improving
            comp = float(np.vdot(sl, zl)) + float(np.vdot(su, zu))
            gap = comp / max(abs(best), 1e-300)
            if gap <= gap_tol and gain <= gap_tol * abs(best):
                break
        primal = -float(np.vdot(f, rho))
        info = {"iterations": it, "gap": gap, "primal": primal}
        return best, rho * self.r_box, self.multipliers(best_y), info


def _step(a: np.ndarray, da: np.ndarray, b: np.ndarray, db: np.ndarray, unit=True) -> float:
    """Largest ``alpha`` (at most 1 when ``unit``) keeping ``a + alpha da, b + alpha db >= 0``."""
    alpha = np.inf
    for v, dv in ((a, da), (b, db)):
        neg = dv < 0
        if np.any(neg):
            alpha = min(alpha, float(np.min(-v[neg] / dv[neg])))
    return min(alpha, 1.0) if unit else alpha
