"""The ROMPC quadratic program of paper eq. (14), solved with OSQP (no rclpy).

    min  ||x_N||_P^2 + sum_{i<N} ||x_i||_Q^2 + ||u_i||_R^2
    s.t. x_{i+1} = A x_i + B u_i                   (ZOH ROM, eq. 13)
         x_0 = x0                                  (the nominal ROM state x_bar_k)
         hx x_i <= hx_rhs,  i = 1 .. N-1           (tightened state set, IV.E)
         hu u_i <= hu_rhs,  i = 0 .. N-1           (tightened input set)
         Gf x_N <= gf                              (terminal set X_f, IV.B)

The state constraint is not imposed at i = 0: x_0 is data, not a decision, so a row
there could only make the QP infeasible without changing its solution.  Along the
nominal closed loop x_0 is x_1 of the previous plan, which satisfied it; x_N is
constrained by X_f, which lies inside the state set.

Two formulations of the same QP, both built once in the constructor; a solve only
rewrites the x0-dependent vectors and warm-starts from the shifted previous plan:

* ``"condensed"`` (default, the faster one): states eliminated, ``x = Phi x0 + Gamma
  U``; the N m inputs are the variables (dense Hessian ``Gamma'Qbar Gamma + Rbar``,
  positive definite since R is).  Per solve ``q`` and the upper bounds change.
* ``"sparse"``: variables ``[S x_1 .. S x_N, u_0 .. u_{N-1}]`` with the dynamics as
  equality rows; per solve the first n entries of ``l = u`` change.  ``S =
  diag(sqrt(diag P))``: without it the Hessian ``blkdiag(Q, .., P, R)`` spans 1e-4 ..
  1e5 on the ROM and ADMM needs ~5e4 iterations; with it ~50.

Accuracy.  ADMM (OSQP, ``eps`` 1e-6, OSQP's own polishing off) is followed by an
active-set KKT solve on the condensed QP (:meth:`ROMPC._kkt_refine`): the rows OSQP
reports active are held at equality, the equality-constrained QP is solved exactly,
rows are added/dropped until the plan is primal feasible and the multipliers are
nonnegative.  That is OSQP's "polish" done here, with a certificate, because OSQP
1.1's own polish prints an unconditional line to stdout whenever no row is active
(osqp/osqp#785) and can accept a worse point (osqp/osqp#790).

Measured (26-state ROM, N = 20, 60 % state bounds, 200-step closed loop from
scenario A, 2-core machine; wall time of :meth:`ROMPC.solve`, the first solve cold):
condensed median 1.0 ms / max 14 ms (5 ADMM iterations median), sparse 4.4 / 16 ms;
with 30 % input bounds (14 rows active) condensed 0.9 / 24 ms, sparse 3.0 / 20 ms.
Cost within 3e-12 (relative) of :meth:`ROMPC.reference_solve`, violation 0.

Every returned plan is re-simulated from x0 with its inputs; ``cost`` and
``max_violation`` are computed from that plan in the rows' own units, the same way
for both formulations and for :meth:`ROMPC.reference_solve`.  ``ok`` is True only
when the solver converged, the plan is finite and violates no row by more than
``violation_tol``; otherwise ``status`` says why and the plan must not be used (it
holds NaN when the solver produced no finite iterate).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import nnls

# OSQP settings of the run-time QP (any key can be overridden per instance)
DEFAULT_SETTINGS: dict = {
    "eps_abs": 1e-6,
    "eps_rel": 1e-6,
    "polishing": False,  # replaced by the certified active-set step (module docstring)
    "check_termination": 5,  # warm-started solves converge in a few iterations
    "max_iter": 20000,
    "verbose": False,
}
# reference_solve: ADMM alone, driven to 1e-10, on the sparse formulation
REFERENCE_SETTINGS: dict = {
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "polishing": False,
    "max_iter": 1_000_000,
    "verbose": False,
}
FORMULATIONS = ("condensed", "sparse")
# OSQP outcomes whose iterate is worth refining (ok still needs the certificate)
_USABLE = (
    osqp.SolverStatus.OSQP_SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
    osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED,
)


def _matrix(name: str, value, shape: tuple[int | None, int | None]) -> np.ndarray:
    """``value`` as a finite float matrix of ``shape`` (None = any size)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or any(e is not None and e != s for e, s in zip(shape, arr.shape)):
        want = " x ".join("*" if e is None else str(e) for e in shape)
        raise ValueError(f"MPCData.{name} must be a {want} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCData.{name} must be finite (has NaN or inf entries)")
    return arr


def _vector(name: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or arr.size != size:
        raise ValueError(f"MPCData.{name} must be a vector of length {size}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCData.{name} must be finite (has NaN or inf entries)")
    return arr


def _symmetric(name: str, arr: np.ndarray, definite: bool) -> np.ndarray:
    scale = max(1.0, float(np.max(np.abs(arr))))
    if np.max(np.abs(arr - arr.T)) > 1e-9 * scale:
        raise ValueError(f"MPCData.{name} must be symmetric")
    arr = 0.5 * (arr + arr.T)
    low = float(np.min(np.linalg.eigvalsh(arr)))
    if (definite and low <= 0.0) or low < -1e-10 * scale:
        kind = "positive definite" if definite else "positive semidefinite"
        raise ValueError(f"MPCData.{name} must be {kind} (smallest eigenvalue {low:.3g})")
    return arr


@dataclass
class MPCData:
    """Data of the QP (eq. 14); the constraint right-hand sides are the tightened ones."""

    A: np.ndarray  # (n, n) ZOH model x+ = A x + B u
    B: np.ndarray  # (n, m)
    Q: np.ndarray  # (n, n) stage state weight, symmetric PSD
    R: np.ndarray  # (m, m) stage input weight, symmetric PD
    P: np.ndarray  # (n, n) terminal weight, symmetric PSD
    N: int  # horizon
    hx: np.ndarray  # (p, n) state rows, hx x <= hx_rhs
    hx_rhs: np.ndarray  # (p,)
    hu: np.ndarray  # (q, m) input rows, hu u <= hu_rhs
    hu_rhs: np.ndarray  # (q,)
    Gf: np.ndarray  # (r, n) terminal set rows, Gf x_N <= gf
    gf: np.ndarray  # (r,)
    K_t: np.ndarray | None = field(default=None)  # (m, n) terminal law, for the shift

    def __post_init__(self) -> None:
        self.A = _matrix("A", self.A, (None, None))
        n = self.A.shape[0]
        self.A = _matrix("A", self.A, (n, n))
        self.B = _matrix("B", self.B, (n, None))
        m = self.B.shape[1]
        self.Q = _symmetric("Q", _matrix("Q", self.Q, (n, n)), definite=False)
        self.R = _symmetric("R", _matrix("R", self.R, (m, m)), definite=True)
        self.P = _symmetric("P", _matrix("P", self.P, (n, n)), definite=False)
        if isinstance(self.N, bool) or int(self.N) != self.N or self.N < 1:
            raise ValueError(f"MPCData.N must be a positive integer horizon, got {self.N!r}")
        self.N = int(self.N)
        self.hx = _matrix("hx", self.hx, (None, n))
        self.hx_rhs = _vector("hx_rhs", self.hx_rhs, self.hx.shape[0])
        self.hu = _matrix("hu", self.hu, (None, m))
        self.hu_rhs = _vector("hu_rhs", self.hu_rhs, self.hu.shape[0])
        self.Gf = _matrix("Gf", self.Gf, (None, n))
        self.gf = _vector("gf", self.gf, self.Gf.shape[0])
        if self.K_t is not None:
            self.K_t = _matrix("K_t", self.K_t, (m, n))

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]


@dataclass
class MPCSolution:
    """One solve of eq. (14); use the plan only when ``ok``."""

    u0: np.ndarray  # (m,) first input u*_{k|k}
    x_plan: np.ndarray  # (N+1, n), re-simulated from x0 with u_plan
    u_plan: np.ndarray  # (N, m)
    ok: bool
    status: str
    iterations: int  # ADMM iterations
    solve_seconds: float  # wall time of the whole call
    cost: float  # objective of eq. (14) for this plan, x0 term included
    max_violation: float  # max over all inequality rows of (row . z - rhs)+, own units


@dataclass
class _Problem:
    """An OSQP instance and its bound vectors (the x0-dependent part is rewritten)."""

    solver: osqp.OSQP
    lower: np.ndarray
    upper: np.ndarray


class ROMPC:
    """The ROMPC QP (eq. 14), built once, solved per x0 with warm starts.

    ``settings`` override :data:`DEFAULT_SETTINGS` (OSQP setting names).  A plan is
    ``ok`` when its violation is at most ``violation_tol`` (constraint units).
    """

    def __init__(
        self,
        data: MPCData,
        solver: str = "osqp",
        formulation: str = "condensed",
        violation_tol: float = 1e-7,
        **settings,
    ) -> None:
        if not isinstance(data, MPCData):
            raise TypeError(f"ROMPC.data must be an MPCData, got {type(data).__name__}")
        if solver != "osqp":
            raise ValueError(f"ROMPC.solver must be 'osqp' (the only backend), got {solver!r}")
        if formulation not in FORMULATIONS:
            raise ValueError(
                f"ROMPC.formulation must be one of {FORMULATIONS}, got {formulation!r}"
            )
        if not np.isfinite(violation_tol) or violation_tol <= 0.0:
            raise ValueError(f"ROMPC.violation_tol must be a positive number, got {violation_tol}")
        self.data = data
        self.formulation = formulation
        self.violation_tol = float(violation_tol)
        self.settings = {**DEFAULT_SETTINGS, **settings}
        diag_p = np.clip(np.diag(data.P), 0.0, None)
        floor = 1e-12 * max(float(diag_p.max()), 1e-300)
        self._sx = np.sqrt(np.maximum(diag_p, floor)) if diag_p.max() > 0 else np.ones(data.n)
        self._build_condensed()
        self._prob = self._setup(self._problem(formulation), self.settings)
        self._reference: _Problem | None = None
        self._last: MPCSolution | None = None
        self._last_y: np.ndarray | None = None

    # ------------------------------------------------------------------ build
    def _build_condensed(self) -> None:
        """``x_i = Phi_i x0 + Gamma_i U`` (i = 1..N); cost and rows in U."""
        d = self.data
        n, m, N = d.n, d.m, d.N
        phi = np.zeros((N, n, n))
        gamma = np.zeros((N, n, N * m))
        ai = np.eye(n)
        for i in range(N):  # block i holds x_{i+1}
            if i:
                gamma[i] = d.A @ gamma[i - 1]
            gamma[i][:, i * m : (i + 1) * m] = d.B
            ai = d.A @ ai
            phi[i] = ai
        self._phi_flat = phi.reshape(N * n, n)
        self._gamma_flat = gamma.reshape(N * n, N * m)
        # cost U'H U + 2 x0'F'U + const with weights Q (x_1..x_{N-1}) and P (x_N)
        h = np.kron(np.eye(N), d.R)
        f = np.zeros((N * m, n))
        for i, w in enumerate([d.Q] * (N - 1) + [d.P]):
            h += gamma[i].T @ w @ gamma[i]
            f += gamma[i].T @ w @ phi[i]
        self._h2 = h + h.T  # OSQP form: 1/2 U'(2H)U + (2 F x0)'U
        self._f2 = 2.0 * f
        self._chol = sla.cho_factor(self._h2)
        # rows (states i = 1..N-1, inputs, terminal): G U <= w0 - wx x0
        rows, w0, wx = [], [], []
        for i in range(N - 1):
            rows.append(d.hx @ gamma[i])
            w0.append(d.hx_rhs)
            wx.append(d.hx @ phi[i])
        rows.append(np.kron(np.eye(N), d.hu))
        w0.append(np.tile(d.hu_rhs, N))
        wx.append(np.zeros((N * d.hu.shape[0], n)))
        rows.append(d.Gf @ gamma[N - 1])
        w0.append(d.gf)
        wx.append(d.Gf @ phi[N - 1])
        self._g = np.vstack(rows)
        self._w0 = np.concatenate(w0)
        self._wx = np.vstack(wx)
        self._gnorm = np.maximum(np.linalg.norm(self._g, axis=1), 1e-300)
        self._y_chol = sla.solve_triangular(  # L^-1 G' for the KKT step
            np.tril(self._chol[0]) if self._chol[1] else np.triu(self._chol[0]).T,
            self._g.T,
            lower=True,
        )

    def _problem(self, formulation: str) -> dict:
        """OSQP data at x0 = 0."""
        if formulation == "condensed":
            return {
                "P": sp.triu(sp.csc_matrix(self._h2), format="csc"),
                "q": np.zeros(self._h2.shape[0]),
                "A": sp.csc_matrix(self._g),
                "l": np.full(self._g.shape[0], -np.inf),
                "u": self._w0.copy(),
            }
        d = self.data
        n, N = d.n, d.N
        s, s_inv = np.diag(self._sx), np.diag(1.0 / self._sx)
        a_s, b_s = s @ d.A @ s_inv, s @ d.B  # model in the scaled states S x
        hess = sp.block_diag(
            [
                sp.kron(sp.eye(N - 1), s_inv @ d.Q @ s_inv),
                s_inv @ d.P @ s_inv,
                sp.kron(sp.eye(N), d.R),
            ],
            format="csc",
        )
        nx, nu = N * n, N * d.m
        dyn = sp.hstack([sp.eye(nx) - sp.kron(sp.eye(N, k=-1), a_s), -sp.kron(sp.eye(N), b_s)])
        p_x, p_u, p_f = d.hx.shape[0], d.hu.shape[0], d.Gf.shape[0]
        state = sp.hstack(
            [sp.kron(sp.eye(N - 1, N), d.hx @ s_inv), sp.csc_matrix(((N - 1) * p_x, nu))]
        )
        inputs = sp.hstack([sp.csc_matrix((N * p_u, nx)), sp.kron(sp.eye(N), d.hu)])
        term = sp.hstack(
            [sp.csc_matrix((p_f, (N - 1) * n)), d.Gf @ s_inv, sp.csc_matrix((p_f, nu))]
        )
        a = sp.vstack([dyn, state, inputs, term], format="csc")
        return {
            "P": sp.triu(2.0 * hess, format="csc"),
            "q": np.zeros(nx + nu),
            "A": a,
            "l": np.concatenate([np.zeros(nx), np.full(self._w0.size, -np.inf)]),
            "u": np.concatenate([np.zeros(nx), self._w0]),
        }

    @staticmethod
    def _setup(problem: dict, settings: dict) -> _Problem:
        prob = osqp.OSQP()
        prob.setup(**problem, **settings)
        return _Problem(prob, problem["l"].copy(), problem["u"].copy())

    # ------------------------------------------------------------------ solve
    def _check_x0(self, x0) -> np.ndarray:
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.size != self.data.n or not np.all(np.isfinite(x0)):
            raise ValueError(f"ROMPC: x0 must be a finite vector of length {self.data.n}")
        return x0

    def _update(self, prob: _Problem, formulation: str, x0: np.ndarray) -> None:
        if formulation == "condensed":
            prob.solver.update(q=self._f2 @ x0, u=self._w0 - self._wx @ x0)
        else:
            sax0 = self._sx * (self.data.A @ x0)
            prob.lower[: sax0.size] = sax0
            prob.upper[: sax0.size] = sax0
            prob.solver.update(l=prob.lower, u=prob.upper)

    def _inputs_of(self, formulation: str, z: np.ndarray) -> np.ndarray:
        d = self.data
        if formulation == "condensed":
            return z.reshape(d.N, d.m)
        return z[d.N * d.n :].reshape(d.N, d.m)

    def _ineq_duals(self, formulation: str, y: np.ndarray) -> np.ndarray:
        """Multipliers of the inequality rows, in the order of the condensed rows."""
        return y if formulation == "condensed" else y[self.data.N * self.data.n :]

    def _warm_start(self) -> None:
        """Primal and dual warm start from the previous solution shifted by one step."""
        last = self._last
        if last is None:
            return
        shifted = self.shifted_plan(last)
        if not np.all(np.isfinite(shifted.u_plan)):
            return
        if self.formulation == "condensed":
            z = shifted.u_plan.ravel()
        else:
            z = np.concatenate([(shifted.x_plan[1:] * self._sx).ravel(), shifted.u_plan.ravel()])
        self._prob.solver.warm_start(x=z, y=self._shift_duals(self._last_y))

    def _shift_duals(self, y: np.ndarray) -> np.ndarray:
        d = self.data
        N, p_x, p_u = d.N, d.hx.shape[0], d.hu.shape[0]
        y = y.copy()
        blocks = [((N - 1) * p_x, p_x, True), (N * p_u, p_u, True)]
        if self.formulation == "sparse":  # dynamics multipliers: keep the last block
            blocks.insert(0, (N * d.n, d.n, False))
        start = 0
        for size, step, zero_last in blocks:
            seg = y[start : start + size]
            if size > step:
                seg[:-step] = seg[step:].copy()
            if zero_last:
                seg[-step:] = 0.0
            start += size
        return y

    def solve(self, x0) -> MPCSolution:
        """Solve eq. (14) from ``x0``; see :class:`MPCSolution` for the fields.

        ADMM, then the active-set KKT step.  Should that step fail, ADMM continues
        once from where it stopped with ``eps`` tightened 1000-fold and the step is
        retried; failing that, the (tight) ADMM plan is returned, judged by its
        violation, with the failure in ``status``.
        """
        t0 = time.perf_counter()
        x0 = self._check_x0(x0)
        prob = self._prob.solver
        self._update(self._prob, self.formulation, x0)
        self._warm_start()
        res = prob.solve(raise_error=False)
        sol, y, refined = self._finish(x0, res, self.formulation, t0, refine=True)
        if not refined and res.info.status_val in _USABLE:
            eps = {k: self.settings[k] for k in ("eps_abs", "eps_rel")}
            prob.update_settings(**{k: v * 1e-3 for k, v in eps.items()})
            prob.warm_start(x=res.x, y=res.y)
            iters = sol.iterations
            res = prob.solve(raise_error=False)
            prob.update_settings(**eps)
            sol, y, refined = self._finish(x0, res, self.formulation, t0, refine=True)
            sol.iterations += iters
            sol.status = f"{sol.status} (after a tighter ADMM pass)"
        if sol.ok:
            self._last, self._last_y = sol, y
        else:
            self._last, self._last_y = None, None
        return sol

    def _finish(
        self, x0, res, formulation: str, t0: float, refine: bool
    ) -> tuple[MPCSolution, np.ndarray | None, bool]:
        """``(plan, OSQP multipliers, refined)`` from an OSQP result: KKT step, judgement."""
        d = self.data
        status, iters = str(res.info.status), int(res.info.iter)
        z = None if res.x is None else np.array(res.x, dtype=float)
        y = None if res.y is None else np.array(res.y, dtype=float)
        if (
            res.info.status_val not in _USABLE
            or z is None
            or y is None
            or z.size == 0
            or not (np.all(np.isfinite(z)) and np.all(np.isfinite(y)))
        ):
            sol = self.evaluate(x0, np.full((d.N, d.m), np.nan))
            sol.ok, sol.status = False, f"{status} (no plan)"
            sol.iterations, sol.solve_seconds = iters, time.perf_counter() - t0
            return sol, None, False
        u = self._inputs_of(formulation, z).ravel()
        refined = False
        if refine:
            u_ref, cert = self._kkt_refine(x0, u, self._ineq_duals(formulation, y))
            if cert["ok"]:
                u, refined = u_ref, True
                status = f"{status}, KKT-refined ({cert['active']} active rows)"
            else:
                status = f"{status}, KKT step failed ({cert['reason']})"
        sol = self.evaluate(x0, u.reshape(d.N, d.m))
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED and not refined:
            sol.ok = False
        elif not sol.ok:
            status = f"{status}; plan violates a row by {sol.max_violation:.3g}"
        sol.status = status
        sol.iterations, sol.solve_seconds = iters, time.perf_counter() - t0
        return sol, y, refined

    def evaluate(self, x0, u_plan) -> MPCSolution:
        """Plan from ``x0`` under ``u_plan`` (N, m): states, cost and max violation.

        States by ``x_i = Phi_i x0 + Gamma_i U`` (the ZOH recursion, unrolled once).

        ``ok`` is True when the plan is finite and violates no row by more than
        ``violation_tol``.
        """
        d = self.data
        x0 = self._check_x0(x0)
        u_plan = np.asarray(u_plan, dtype=float).reshape(d.N, d.m)
        x_plan = np.empty((d.N + 1, d.n))
        x_plan[0] = x0
        x_plan[1:] = (self._phi_flat @ x0 + self._gamma_flat @ u_plan.ravel()).reshape(d.N, d.n)
        finite = bool(np.all(np.isfinite(x_plan)) and np.all(np.isfinite(u_plan)))
        if finite:
            qx = np.einsum("ij,jk,ik->", x_plan[: d.N], d.Q, x_plan[: d.N])
            ru = np.einsum("ij,jk,ik->", u_plan, d.R, u_plan)
            cost = float(qx + ru + x_plan[d.N] @ d.P @ x_plan[d.N])
            viol = max(
                float(np.max(x_plan[1 : d.N] @ d.hx.T - d.hx_rhs, initial=0.0)),
                float(np.max(u_plan @ d.hu.T - d.hu_rhs, initial=0.0)),
                float(np.max(d.Gf @ x_plan[d.N] - d.gf, initial=0.0)),
            )
        else:
            cost, viol = np.nan, np.inf
        ok = finite and viol <= self.violation_tol
        return MPCSolution(
            u0=u_plan[0].copy(),
            x_plan=x_plan,
            u_plan=u_plan.copy(),
            ok=ok,
            status="feasible plan" if ok else ("not finite" if not finite else "infeasible plan"),
            iterations=0,
            solve_seconds=0.0,
            cost=cost,
            max_violation=viol,
        )

    def shifted_plan(self, previous: MPCSolution, k_t: np.ndarray | None = None) -> MPCSolution:
        """``previous`` shifted by one step and completed with ``u = K_t x_N``.

        The candidate of the recursive-feasibility argument: from ``x_1 =
        previous.x_plan[1]`` the inputs ``u_1 .. u_{N-1}, K_t x_N`` keep every
        constraint when ``previous`` did (X_f is invariant and admissible under K_t).
        ``k_t`` defaults to ``data.K_t`` (zero input when neither is given).
        """
        d = self.data
        k_t = d.K_t if k_t is None else np.asarray(k_t, dtype=float)
        x_n = previous.x_plan[d.N]
        u_last = np.zeros(d.m) if k_t is None else k_t @ x_n
        u_plan = np.vstack([previous.u_plan[1:], u_last[None, :]])
        sol = self.evaluate(previous.x_plan[1], u_plan)
        sol.ok = sol.ok and previous.ok
        sol.status = "shifted" if sol.ok else f"shifted ({sol.status})"
        return sol

    # -------------------------------------------------------------- reference
    def reference_solve(self, x0) -> MPCSolution:
        """High-accuracy solution by a different method than :meth:`solve`.

        Plain ADMM (OSQP without any polishing or active-set step) on the scaled
        sparse formulation, driven to eps 1e-10; no warm start.  ``status`` also
        reports the KKT stationarity residual of the result (with OSQP's multipliers,
        relative to the gradient scale).
        """
        t0 = time.perf_counter()
        x0 = self._check_x0(x0)
        if self._reference is None:
            self._reference = self._setup(self._problem("sparse"), REFERENCE_SETTINGS)
        prob = self._reference
        self._update(prob, "sparse", x0)
        prob.solver.warm_start(x=np.zeros(prob.solver.n), y=np.zeros(prob.solver.m))
        res = prob.solver.solve(raise_error=False)
        sol, y, _ = self._finish(x0, res, "sparse", t0, refine=False)
        if y is not None:
            stat = self._stationarity(x0, sol.u_plan.ravel(), self._ineq_duals("sparse", y))
            sol.status = f"reference: {sol.status}, KKT stationarity {stat:.1e}"
        else:
            sol.status = f"reference: {sol.status}"
        return sol

    def _stationarity(self, x0: np.ndarray, u: np.ndarray, y: np.ndarray) -> float:
        """``||2H U + 2F x0 + G'y|| / max(1, ||2F x0||, ||2H U||)``."""
        q = self._f2 @ x0
        hu_ = self._h2 @ u
        return float(np.linalg.norm(hu_ + q + self._g.T @ y)) / max(
            1.0, float(np.linalg.norm(q)), float(np.linalg.norm(hu_))
        )

    # ------------------------------------------------------- active-set step
    def _kkt_refine(self, x0: np.ndarray, u: np.ndarray, y: np.ndarray, max_rounds: int = 30):
        """Exact solution of the condensed QP near ``(u, y)`` by a primal-dual active set.

        ``min 1/2 U'H2 U + q'U s.t. G U <= w``.  The working set W starts as the rows
        with a positive multiplier or (almost) zero slack; each round solves the
        equality-constrained QP on W through the Schur complement ``M = G_W H2^-1
        G_W'`` (H2 > 0 is factorised once), then adds the most violated row or drops
        the most negative multiplier.  Accepted (the KKT certificate) when every row
        holds to 1e-9 of ``max(1, |rhs|)``, the rows of W are tight, the multipliers
        are >= 0 (NNLS when the rows of W are dependent) and the stationarity residual
        is below 1e-8 of the gradient scale.  Returns ``(U, cert)``; on failure ``U``
        is the input ``u`` unchanged and ``cert["reason"]`` says why.
        """
        q = self._f2 @ x0
        w = self._w0 - self._wx @ x0
        gn = self._gnorm
        wscale = np.maximum(np.abs(w), 1.0)
        slack = (w - self._g @ u) / wscale
        ymax = max(float(np.max(np.abs(y), initial=0.0)), 1.0)
        active = np.flatnonzero((y > 1e-6 * ymax) | (slack < 1e-7))
        u_free = -sla.cho_solve(self._chol, q)
        cert = {"ok": False, "active": 0, "reason": "no convergence"}
        for _ in range(max_rounds):
            if active.size:
                yw = self._y_chol[:, active]
                mat = yw.T @ yw
                rhs = self._g[active] @ u_free - w[active]
                lam = np.linalg.lstsq(mat, rhs, rcond=1e-13)[0]
                cand = u_free - sla.cho_solve(self._chol, self._g[active].T @ lam)
            else:
                lam, cand = np.zeros(0), u_free
            viol = (self._g @ cand - w) / wscale
            worst = int(np.argmax(viol))
            if viol[worst] > 1e-9:
                active = np.union1d(active, [worst])
                continue
            if active.size and np.min(lam) < -1e-9 * max(1.0, float(np.max(np.abs(lam)))):
                # negative multiplier: unique (then drop it) or non-unique (try NNLS)
                grad = self._h2 @ cand + q
                lam_nn, resid = nnls(self._g[active].T, -grad, maxiter=20 * active.size + 100)
                gscale = max(1.0, float(np.linalg.norm(q)), float(np.linalg.norm(grad)))
                if resid > 1e-9 * gscale:
                    active = np.delete(active, int(np.argmin(lam * gn[active])))
                    continue
                lam = lam_nn
            # certificate: W tight (complementarity), stationarity with lam >= 0
            lam = np.maximum(lam, 0.0)
            grad = self._h2 @ cand + q
            resid = float(np.linalg.norm(grad + self._g[active].T @ lam))
            gscale = max(1.0, float(np.linalg.norm(q)), float(np.linalg.norm(grad)))
            if active.size and np.max(np.abs(viol[active])) > 1e-8:
                cert["reason"] = "working set not simultaneously tight"
            elif resid > 1e-8 * gscale:
                cert["reason"] = f"stationarity residual {resid / gscale:.1e}"
            else:
                cert = {"ok": True, "active": active.size, "reason": ""}
                return cand, cert
            return u, cert
        cert["reason"] = f"no convergence in {max_rounds} active-set rounds"
        return u, cert
