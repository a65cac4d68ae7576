"""The ROMPC quadratic program of paper eq. (14): DAQP (default) or OSQP (no rclpy).

    min  ||x_N||_P^2 + sum_{i<N} ||x_i||_Q^2 + ||u_i||_R^2
    s.t. x_{i+1} = A x_i + B u_i                   (ZOH ROM, eq. 13)
         x_0 = x0                                  (the nominal ROM state x_bar_k)
         hx x_i <= hx_rhs,  i = 1 .. N-1           (tightened state set, IV.E)
         hu u_i <= hu_rhs,  i = 0 .. N-1           (tightened input set)
         Gf x_N <= gf                              (terminal set X_f, IV.B)
         hx (A_s x_i + B_s u_i) <= hx_rhs,         (between samples, optional:
             i = 0 .. N-1, s = 1 .. S-1             ``MPCData.sub_A``, ``sub_B``)

The state constraint is not imposed at i = 0: x_0 is data, not a decision, so a row
there could only make the QP infeasible without changing its solution.  Along the
nominal closed loop x_0 is x_1 of the previous plan, which satisfied it; x_N is
constrained by X_f, which lies inside the state set.

**Between samples.**  The nominal ROM is stepped every substep ``h = dt / S`` under the
held ``u_i`` (eq. 12), so between two samples it passes through ``x_{i,s} = A_s x_i +
B_s u_i`` (``A_s, B_s``: the ZOH over ``s h``).  The error bounds of the default
tightening hold at every substep against that trajectory
(:mod:`offline.synthesis.tightening`), so the QP keeps it in the tightened set too,
with ``(S - 1) N`` more blocks of state rows (on the default model 960 rows besides the
536 of the samples); the terminal set is admissible between samples as well
(:mod:`offline.synthesis.terminal_set`).

Condensed form (states eliminated, ``x = Phi x0 + Gamma U``): the N m inputs are the
variables, ``min 1/2 U'H2 U + (F2 x0)'U  s.t.  G U <= w0 - Wx x0`` with the dense
Hessian ``H2 = 2 (Gamma'Qbar Gamma + Rbar)`` (positive definite since R is).  Everything
but the two x0-dependent vectors is built once in the constructor; one matrix-vector
product per solve gives both of them (and ``L^-1 q`` and ``Phi x0``), one product with the
solution ``U`` the states, the rows and the certificate's ``L'U``.

Backends (``solver=``):

* ``"daqp"`` (default, the fastest measured): DAQP's dual active-set method on the
  condensed QP; the Hessian is factorised once at setup, a solve only updates ``q`` and
  the upper bounds and starts from the previous working set shifted by one stage.
  DAQP's answer is accepted only with a **duality-gap certificate**: for the returned
  ``U`` and any multipliers ``lam >= 0`` (DAQP's, clipped at 0), weak duality gives
  ``J(U) - J* <= gap = 1/2 ||L'U + L^-1 (q + G'lam)||^2 + lam'(w - G U)`` (``H2 = L L'``),
  so ``gap <= 1e-9 J(U)`` proves the objective within 1e-9 (relative) of the optimum, with
  the violation measured separately on the plan.  Without the certificate DAQP is re-run
  from an empty working set; failing that, the QP has failed (``ok`` False, ``status``
  says why) and the caller flies the shifted plan. There is no second solver behind
  DAQP: the OSQP one that was tried called feasible states near the boundary
  infeasible and took seconds.
* ``"osqp"``: ADMM (OSQP, ``eps`` 1e-6, OSQP's own polishing off) followed by an active-set
  KKT solve on the condensed QP (:meth:`ROMPC._kkt_refine`): the rows OSQP reports
  active are held at equality, the equality-constrained QP is solved exactly, rows are
  added/dropped until the plan is primal feasible and the multipliers are nonnegative.
  That is OSQP's "polish" done here, with a certificate, because OSQP 1.1's own polish
  prints an unconditional line to stdout whenever no row is active (osqp/osqp#785) and
  can accept a worse point (osqp/osqp#790).  Two formulations (``formulation=``):
  ``"condensed"`` (per solve ``q`` and the upper bounds change) and ``"sparse"``
  (variables ``[S x_1 .. S x_N, u_0 .. u_{N-1}]`` with the dynamics as equality rows;
  per solve the first n entries of ``l = u`` change; ``S = diag(sqrt(diag P))``: without
  it the Hessian ``blkdiag(Q, .., P, R)`` spans 1e-4 .. 1e5 on the ROM and ADMM needs
  ~5e4 iterations; with it ~50).  DAQP solves the condensed form only.

Measured (default bundle: 26-state ROM, N = 20, m = 2, 536 rows of which 228 terminal;
the 1600 nominal states of scenarios A and B in closed-loop order; ``python -m
bench.mpc_step``, figures and machine load in docs/benchmarks.md): DAQP 0.13 ms median,
0.29 ms max per :meth:`ROMPC.solve` (0.15 ms median on the 2-core machine at load 8),
OSQP + KKT step 1.0-1.2 ms median; both within 1e-14 (relative) of an independent
interior-point reference.

Judging a plan.  :meth:`ROMPC.solve` returns ``x_plan = Phi x0 + Gamma U``, the
violation of the rows ``G U <= w0 - Wx x0`` (the rows of eq. 14 on those states and
inputs, in their own units) and ``cost = J(U) = x0'P0 x0 + 1/2 ||L'U + L^-1 q||^2`` (P0
the finite-horizon Riccati matrix: both terms nonnegative, no cancellation), computed
the same way for every backend from one product with ``U``.  :meth:`ROMPC.evaluate`
computes the same three independently of the condensed cost and rows (the states, the
sums of quadratic terms, ``hx``/``hu``/``Gf`` on the states); it judges
:meth:`ROMPC.reference_solve`, and the tests check that both agree to round-off.
``ok`` is True only when the solver converged (OSQP: or its plan passed the KKT step;
DAQP: with the certificate), the plan is finite and violates no row by more than
``violation_tol``; otherwise ``status`` says why and the plan must not be used (it holds
NaN when the solver produced no plan, e.g. for an infeasible QP, which DAQP detects and
reports without a fallback).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import daqp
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
SOLVERS = ("daqp", "osqp")
# DAQP settings of the run-time QP (any DAQP setting can be overridden per instance):
# rows are accepted by DAQP to 1e-10 (the plan must hold them to violation_tol = 1e-7)
DAQP_SETTINGS: dict = {"primal_tol": 1e-10, "iter_limit": 2000}
# the certificate: gap <= GAP_RTOL J(U) (+ round-off of the terms of J, GAP_ROUNDOFF)
GAP_RTOL = 1e-9
GAP_ROUNDOFF = 1e-13
_DAQP_INF = 1e30  # DAQP's "no bound"
_DAQP_EXIT = {
    1: "optimal",
    2: "soft optimal",
    -1: "primal infeasible",
    -2: "cycling detected",
    -3: "unbounded",
    -4: "iteration limit reached",
    -5: "nonconvex problem",
    -6: "initial working set overdetermined",
    -7: "time limit reached",
}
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
    # (S-1, n, n), (S-1, n, m): the nominal at substep s of a step, A_s x_i + B_s u_i
    sub_A: np.ndarray | None = field(default=None)
    sub_B: np.ndarray | None = field(default=None)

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
        if (self.sub_A is None) != (self.sub_B is None):
            raise ValueError("MPCData.sub_A and MPCData.sub_B must be given together")
        if self.sub_A is not None:
            self.sub_A = np.asarray(self.sub_A, dtype=float)
            self.sub_B = np.asarray(self.sub_B, dtype=float)
            k = self.sub_A.shape[0] if self.sub_A.ndim == 3 else -1
            for name, arr, shape in (
                ("sub_A", self.sub_A, (k, n, n)),
                ("sub_B", self.sub_B, (k, n, m)),
            ):
                if k < 0 or arr.shape != shape or not np.all(np.isfinite(arr)):
                    raise ValueError(
                        f"MPCData.{name} must be a finite stack of shape (S-1, {shape[1]}, "
                        f"{shape[2]}), got {arr.shape}"
                    )

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def n_sub(self) -> int:
        """Substeps between samples with state rows (``S - 1``; 0 without them)."""
        return 0 if self.sub_A is None else int(self.sub_A.shape[0])


@dataclass
class MPCSolution:
    """One solve of eq. (14); use the plan only when ``ok``."""

    u0: np.ndarray  # (m,) first input u*_{k|k}
    x_plan: np.ndarray  # (N+1, n), re-simulated from x0 with u_plan
    u_plan: np.ndarray  # (N, m)
    ok: bool
    status: str
    iterations: int  # solver iterations (ADMM or active-set)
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

    ``solver``: ``"daqp"`` (default) or ``"osqp"`` (module docstring); ``formulation``
    (OSQP only): ``"condensed"`` or ``"sparse"``.  ``settings`` override the backend's
    defaults, :data:`DAQP_SETTINGS` or :data:`DEFAULT_SETTINGS` (DAQP or OSQP setting
    names).  A plan is ``ok`` when its violation is at most ``violation_tol``
    (constraint units).
    """

    def __init__(
        self,
        data: MPCData,
        solver: str = "daqp",
        formulation: str = "condensed",
        violation_tol: float = 1e-7,
        **settings,
    ) -> None:
        if not isinstance(data, MPCData):
            raise TypeError(f"ROMPC.data must be an MPCData, got {type(data).__name__}")
        if solver not in SOLVERS:
            raise ValueError(f"ROMPC.solver must be one of {SOLVERS}, got {solver!r}")
        if formulation not in FORMULATIONS:
            raise ValueError(
                f"ROMPC.formulation must be one of {FORMULATIONS}, got {formulation!r}"
            )
        if solver == "daqp" and formulation != "condensed":
            raise ValueError(
                f"ROMPC.formulation must be 'condensed' with solver 'daqp' (a dense "
                f"active-set method), got {formulation!r}"
            )
        if not np.isfinite(violation_tol) or violation_tol <= 0.0:
            raise ValueError(f"ROMPC.violation_tol must be a positive number, got {violation_tol}")
        self.data = data
        self.solver = solver
        self.formulation = formulation
        self.violation_tol = float(violation_tol)
        diag_p = np.clip(np.diag(data.P), 0.0, None)
        floor = 1e-12 * max(float(diag_p.max()), 1e-300)
        self._sx = np.sqrt(np.maximum(diag_p, floor)) if diag_p.max() > 0 else np.ones(data.n)
        self._build_condensed()
        self._reference: _Problem | None = None
        self._last: MPCSolution | None = None
        self._last_y: np.ndarray | None = None
        self._last_active: np.ndarray | None = None  # DAQP working set of the last ok plan
        self._prob_: _Problem | None = None  # OSQP (built on first use with "daqp")
        if solver == "daqp":
            self.settings = self._setup_daqp(settings)
            self._osqp_settings = dict(DEFAULT_SETTINGS)
        else:
            self.settings = self._osqp_settings = {**DEFAULT_SETTINGS, **settings}
            self._prob_ = self._setup(self._problem(formulation), self.settings)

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
        # between samples (stage-major: stage i, then substep s): hx (A_s x_i + B_s u_i)
        for i in range(N if d.n_sub else 0):
            phi_i = np.eye(n) if i == 0 else phi[i - 1]
            gamma_i = np.zeros((n, N * m)) if i == 0 else gamma[i - 1]
            for a_s, b_s in zip(d.sub_A, d.sub_B, strict=True):
                row = d.hx @ a_s @ gamma_i
                row[:, i * m : (i + 1) * m] += d.hx @ b_s
                rows.append(row)
                w0.append(d.hx_rhs)
                wx.append(d.hx @ a_s @ phi_i)
        self._g = np.vstack(rows)
        self._w0 = np.concatenate(w0)
        self._wx = np.vstack(wx)
        self._gnorm = np.maximum(np.linalg.norm(self._g, axis=1), 1e-300)
        low = np.tril(self._chol[0]) if self._chol[1] else np.triu(self._chol[0]).T
        self._y_chol = sla.solve_triangular(low, self._g.T, lower=True)  # L^-1 G'
        self._lt = np.ascontiguousarray(low.T)  # H2 = L L'
        # the unconstrained optimum J_free(x0) = x0'P0 x0 (finite-horizon Riccati from P)
        # and J(U) = J_free(x0) + 1/2 ||L'U + L^-1 q||^2: two nonnegative terms
        p0 = d.P
        for _ in range(N):
            bp = d.B.T @ p0
            p0 = d.Q + d.A.T @ p0 @ d.A - (bp @ d.A).T @ np.linalg.solve(d.R + bp @ d.B, bp @ d.A)
            p0 = 0.5 * (p0 + p0.T)
        ev, vec = np.linalg.eigh(p0)
        c_free = np.sqrt(np.clip(ev, 0.0, None))[:, None] * vec.T  # P0 = C'C
        # one product per x0 and one per plan U (slices below):
        #   fw @ x0 = [q; w - w0; L^-1 q; C x0; x_0..x_N of U = 0]   (q = F2 x0, w = w0 - Wx x0)
        #   gu @ U  = [x_0..x_N of x0 = 0; G U; L'U]
        nu, nr = N * m, self._g.shape[0]
        linv_f2 = sla.solve_triangular(low, self._f2, lower=True)
        phi_full = np.vstack([np.eye(n), self._phi_flat])
        gamma_full = np.vstack([np.zeros((n, nu)), self._gamma_flat])
        self._fw = np.vstack([self._f2, -self._wx, linv_f2, c_free, phi_full])
        self._gu = np.vstack([gamma_full, self._g, self._lt])
        k, n_x = np.cumsum([0, nu, nr, nu, n, (N + 1) * n]), (N + 1) * n
        self._sl_q, self._sl_w, self._sl_lq = (
            slice(k[0], k[1]),
            slice(k[1], k[2]),
            slice(k[2], k[3]),
        )
        self._sl_free, self._sl_x = slice(k[3], k[4]), slice(k[4], k[5])
        self._sl_gx, self._sl_g, self._sl_lt = (
            slice(0, n_x),
            slice(n_x, n_x + nr),
            slice(n_x + nr, None),
        )
        # working-set shift: rows of G are states (i = 1..N-1), inputs (0..N-1), terminal,
        # between samples (0..N-1); a stage row moves one stage earlier (-1: first stage,
        # leaves), the terminal rows stay
        shift = np.arange(self._g.shape[0])
        for start, size, step in self._stage_blocks():
            seg = shift[start : start + size]
            seg -= step
            seg[seg < start] = -1
        self._shift_map = shift
        self._no_rows = np.zeros(0, dtype=np.intp)

    def _stage_blocks(self) -> list[tuple[int, int, int]]:
        """``(first row, rows, rows per stage)`` of each block of per-stage rows of G."""
        d = self.data
        p_x, p_u, p_f = d.hx.shape[0], d.hu.shape[0], d.Gf.shape[0]
        n_x, n_u, p_s = (d.N - 1) * p_x, d.N * p_u, d.n_sub * p_x
        blocks = [(0, n_x, p_x), (n_x, n_u, p_u)]
        if p_s:
            blocks.append((n_x + n_u + p_f, d.N * p_s, p_s))
        return blocks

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
        blocks = [dyn, state, inputs, term]
        if d.n_sub:  # between samples: stage 0 on u_0 (x0 enters the bound), stage i on x_i, u_i
            p_s = d.n_sub * p_x
            sub = np.zeros((N * p_s, nx + nu))
            hxa = np.vstack([d.hx @ a_s @ s_inv for a_s in d.sub_A])
            hxb = np.vstack([d.hx @ b_s for b_s in d.sub_B])
            for i in range(N):
                rows = slice(i * p_s, (i + 1) * p_s)
                if i:
                    sub[rows, (i - 1) * n : i * n] = hxa
                sub[rows, nx + i * d.m : nx + (i + 1) * d.m] = hxb
            blocks.append(sp.csc_matrix(sub))
        a = sp.vstack(blocks, format="csc")
        return {
            "P": sp.triu(2.0 * hess, format="csc"),
            "q": np.zeros(nx + nu),
            "A": a,
            "l": np.concatenate([np.zeros(nx), np.full(self._w0.size, -np.inf)]),
            "u": np.concatenate([np.zeros(nx), self._w0]),
        }

    def _setup_daqp(self, settings: dict) -> dict:
        """DAQP workspace on the condensed QP at x0 = 0 (H2 factorised here, once)."""
        model = daqp.Model()
        known = dict(model.settings)
        unknown = sorted(set(settings) - set(known))
        if unknown:
            raise ValueError(
                f"ROMPC: unknown DAQP setting(s) {', '.join(map(repr, unknown))}; "
                f"expected any of {', '.join(sorted(known))}"
            )
        merged = {**known, **DAQP_SETTINGS, **settings}
        rows = self._g.shape[0]
        self._daqp_held: np.ndarray | None = self._no_rows  # DAQP's working set
        self._daqp_lower = np.full(rows, -_DAQP_INF)
        self._sense_cold = np.zeros(rows, dtype=np.int32)
        model.setup(
            self._h2,
            np.zeros(self._h2.shape[0]),
            self._g,
            np.minimum(self._w0, _DAQP_INF),
            self._daqp_lower,
            self._sense_cold.copy(),
        )
        model.settings = merged
        self._daqp = model
        return {k: merged[k] for k in {**DAQP_SETTINGS, **settings}}

    @property
    def _prob(self) -> _Problem:
        """The OSQP instance of :attr:`formulation` (with DAQP: the fallback, built once)."""
        if self._prob_ is None:
            self._prob_ = self._setup(self._problem(self.formulation), self._osqp_settings)
        return self._prob_

    @staticmethod
    def _setup(problem: dict, settings: dict) -> _Problem:
        prob = osqp.OSQP()
        prob.setup(**problem, **settings)
        return _Problem(prob, problem["l"].copy(), problem["u"].copy())

    # ------------------------------------------------------------------ solve
    def _check_x0(self, x0) -> np.ndarray:
        x0 = np.asarray(x0, dtype=float).ravel()
        if x0.size != self.data.n or not math.isfinite(x0.sum()):
            raise ValueError(f"ROMPC: x0 must be a finite vector of length {self.data.n}")
        return x0

    def _update(self, prob: _Problem, formulation: str, x0: np.ndarray) -> None:
        if formulation == "condensed":
            prob.solver.update(q=self._f2 @ x0, u=self._w0 - self._wx @ x0)
        else:
            sax0 = self._sx * (self.data.A @ x0)
            prob.lower[: sax0.size] = sax0
            prob.upper[: sax0.size] = sax0
            if self.data.n_sub:  # the rows between samples of stage 0 carry x0 in the bound
                start, _, p_s = self._stage_blocks()[-1]
                rows = slice(start, start + p_s)
                dyn = self.data.N * self.data.n  # the dynamics rows come first
                prob.upper[dyn + start : dyn + start + p_s] = self._w0[rows] - self._wx[rows] @ x0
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
        y = y.copy()
        # (first row, rows, rows per stage, zero the last stage) in y's order
        off = d.N * d.n if self.formulation == "sparse" else 0
        blocks = [(start + off, size, step, True) for start, size, step in self._stage_blocks()]
        if self.formulation == "sparse":  # dynamics multipliers: keep the last block
            blocks.insert(0, (0, d.N * d.n, d.n, False))
        for start, size, step, zero_last in blocks:
            seg = y[start : start + size]
            if size > step:
                seg[:-step] = seg[step:].copy()
            if zero_last:
                seg[-step:] = 0.0
        return y

    def solve(self, x0) -> MPCSolution:
        """Solve eq. (14) from ``x0``; see :class:`MPCSolution` for the fields.

        DAQP: warm-started dual active set, accepted with the duality-gap certificate
        (module docstring); without it, a cold DAQP run; without it again, the QP has
        failed (``ok`` False) and the caller flies the shifted plan.  OSQP: ADMM, then the active-set KKT step.  Should that step fail,
        ADMM continues once from where it stopped with ``eps`` tightened 1000-fold and
        the step is retried; failing that, the (tight) ADMM plan is returned, judged by
        its violation, with the failure in ``status``.
        """
        t0 = time.perf_counter()
        x0 = self._check_x0(x0)
        if self.solver == "daqp":
            return self._solve_daqp(x0, t0)
        return self._solve_osqp(x0, t0)

    def _solve_osqp(self, x0: np.ndarray, t0: float) -> MPCSolution:
        prob = self._prob.solver
        self._update(self._prob, self.formulation, x0)
        self._warm_start()
        res = prob.solve(raise_error=False)
        sol, y, refined = self._finish(x0, res, self.formulation, t0, refine=True)
        if not refined and res.info.status_val in _USABLE:
            eps = {k: self._osqp_settings[k] for k in ("eps_abs", "eps_rel")}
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

    # ------------------------------------------------------------------- DAQP
    def _shift_active(self, active: np.ndarray) -> np.ndarray:
        """Working set of the shifted plan: state and input rows one stage earlier (the
        first stage's rows leave), terminal rows unchanged."""
        if not active.size:
            return active
        rows = self._shift_map[active]
        return rows[rows >= 0]

    def _x0_terms(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(fw @ x0, w)``: the x0 part of everything (slices ``_sl_*``) and the rows'
        right-hand sides ``w = w0 - Wx x0`` (one product)."""
        a = self._fw @ x0
        w = a[self._sl_w]
        w += self._w0
        return a, w

    def _solve_daqp(self, x0: np.ndarray, t0: float) -> MPCSolution:
        terms = self._x0_terms(x0)
        q, w = terms[0][self._sl_q], terms[1]
        model = self._daqp
        warm = self._last_active is not None
        start = self._shift_active(self._last_active) if warm else self._no_rows
        held = self._daqp_held  # DAQP keeps its last working set: rewrite it only if needed
        if (
            held is not None
            and held.size == start.size
            and (not start.size or (held == start).all())
        ):
            model.update(f=q, bupper=w)
        else:
            sense = self._sense_cold.copy()
            sense[start] = 1
            model.update(f=q, bupper=w, sense=sense)
        u, _, flag, info = model.solve()
        iters = int(info["iterations"])
        sol, active = self._daqp_judge(x0, u, flag, info["lam"], terms)
        if active is None and start.size:  # not certified: once more from an empty set
            model.update(sense=self._sense_cold)
            u, _, flag, info = model.solve()
            iters += int(info["iterations"])
            sol, active = self._daqp_judge(x0, u, flag, info["lam"], terms)
            sol.status = f"{sol.status} (after a cold DAQP run)"
        self._daqp_held = active  # None: unknown (the next solve rewrites it)
        # No second solver behind DAQP: an uncertified answer is a failed QP, and the MPC
        # flies the shifted plan (rompc_core.waveoff), the candidate of the recursive-
        # feasibility argument. The OSQP fallback that stood here took 2.1-2.6 s (100
        # times the realtime budget) and, with its default tolerances, called feasible
        # states near the boundary infeasible: less right than DAQP (docs/benchmarks.md).
        return self._daqp_done(sol, active, iters, t0)

    def _daqp_done(self, sol: MPCSolution, active, iters: int, t0: float) -> MPCSolution:
        self._last_active = active if (sol.ok and active is not None) else None
        sol.iterations, sol.solve_seconds = iters, time.perf_counter() - t0
        return sol

    def _daqp_judge(
        self, x0: np.ndarray, u, flag: int, lam, terms: tuple
    ) -> tuple[MPCSolution, np.ndarray | None]:
        """``(plan, working set)`` of a DAQP result; the working set is None unless the
        duality-gap certificate holds (module docstring)."""
        name = _DAQP_EXIT.get(flag, f"exit flag {flag}")
        if flag not in (1, 2) or not math.isfinite(lam.sum()):
            sol, _ = self._assess(x0, np.full(self._h2.shape[0], np.nan), terms)
            sol.ok, sol.status = False, f"DAQP {name} (no plan)"
            return sol, None
        sol, s = self._assess(x0, u, terms)
        if s is None:
            sol.status = f"DAQP {name} (plan not finite)"
            return sol, None
        act = lam.nonzero()[0]
        a, w = terms
        comp = 0.0
        if act.size:  # s = L'U + L^-1 (q + G'lam)
            lam_a = np.maximum(lam[act], 0.0)  # any lam >= 0 gives a lower bound on J*
            s = s + self._y_chol[:, act] @ lam_a
            comp = float(lam_a @ (w[act] - self._g[act] @ u))
        gap = 0.5 * float(s @ s) + comp
        lq = a[self._sl_lq]
        allowed = GAP_RTOL * sol.cost + GAP_ROUNDOFF * float(lq @ lq)
        if not gap <= allowed:
            sol.ok = False
            sol.status = f"DAQP {name}, no certificate (gap {gap:.3g} > {allowed:.3g})"
            return sol, None
        if sol.ok:
            rel = gap / sol.cost if sol.cost > 0 else 0.0
            sol.status = f"DAQP {name}, certified (gap {rel:.0e} of J, {act.size} active rows)"
        else:
            sol.status = f"DAQP {name}; plan violates a row by {sol.max_violation:.3g}"
        return sol, act

    # ------------------------------------------------------------------- OSQP
    def _finish(
        self, x0, res, formulation: str, t0: float, refine: bool
    ) -> tuple[MPCSolution, np.ndarray | None, bool]:
        """``(plan, OSQP multipliers, refined)`` from an OSQP result: KKT step, judgement."""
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
            sol, _ = self._assess(x0, np.full(self._h2.shape[0], np.nan), self._x0_terms(x0))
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
        sol, _ = self._assess(x0, u, self._x0_terms(x0))
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED and not refined:
            sol.ok = False
        elif not sol.ok:
            status = f"{status}; plan violates a row by {sol.max_violation:.3g}"
        sol.status = status
        sol.iterations, sol.solve_seconds = iters, time.perf_counter() - t0
        return sol, y, refined

    def constraint_rows(self, x0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(G, w, w0)``: the QP's inequality rows ``G U <= w = w0 - Wx x0`` in the inputs
        (states ``i = 1..N-1``, inputs, terminal set; module docstring), ``w0`` their bounds
        at ``x0 = 0``."""
        x0 = self._check_x0(x0)
        return self._g.copy(), self._w0 - self._wx @ x0, self._w0.copy()

    def row_group(self, i: int) -> str:
        """What row ``i`` of :meth:`constraint_rows` constrains (e.g. ``"state i=3"``)."""
        (s0, n_s, p_x), (u0, n_u, p_u), *sub = self._stage_blocks()
        if i < s0 + n_s:
            return f"state i={1 + i // p_x}"
        if i < u0 + n_u:
            return f"input i={(i - u0) // p_u}"
        if sub and i >= sub[0][0]:
            j = i - sub[0][0]
            p_sub = sub[0][2]
            return f"between samples i={j // p_sub}, s={1 + (j % p_sub) // p_x}"
        return "terminal set"

    def evaluate(self, x0, u_plan) -> MPCSolution:
        """Plan from ``x0`` under ``u_plan`` (N, m): states, cost and max violation.

        Independently of the condensed QP's cost and rows: the states by the ZOH
        recursion unrolled once (``x_i = Phi_i x0 + Gamma_i U``), the cost of eq. (14) as
        its sum of quadratic terms, the rows ``hx``, ``hu``, ``Gf`` in their own units.  ``ok`` is
        True when the plan is finite and violates no row by more than ``violation_tol``.
        """
        d = self.data
        x0 = self._check_x0(x0)
        u_plan = np.array(u_plan, dtype=float).reshape(d.N, d.m)  # a copy: the plan owns it
        x_plan = np.empty((d.N + 1, d.n))
        x_plan[0] = x0
        x_plan[1:] = (self._phi_flat @ x0 + self._gamma_flat @ u_plan.ravel()).reshape(d.N, d.n)
        cost, viol = np.nan, np.inf
        if np.isfinite(x_plan).all() and np.isfinite(u_plan).all():
            xs, x_n = x_plan[: d.N], x_plan[d.N]
            cost = float(np.vdot(xs @ d.Q, xs) + np.vdot(u_plan @ d.R, u_plan) + x_n @ d.P @ x_n)
            viol = max(
                0.0,
                float((x_plan[1 : d.N] @ d.hx.T - d.hx_rhs).max(initial=0.0)),
                float((u_plan @ d.hu.T - d.hu_rhs).max(initial=0.0)),
                float((d.Gf @ x_n - d.gf).max(initial=0.0)),
                *(  # between samples: x_{i,s} = A_s x_i + B_s u_i
                    float(((xs @ a_s.T + u_plan @ b_s.T) @ d.hx.T - d.hx_rhs).max(initial=0.0))
                    for a_s, b_s in (zip(d.sub_A, d.sub_B, strict=True) if d.n_sub else ())
                ),
            )
        return self._solution(x_plan, u_plan, cost, viol)

    def _solution(self, x_plan, u_plan, cost: float, viol: float) -> MPCSolution:
        finite = math.isfinite(cost)
        ok = finite and viol <= self.violation_tol
        return MPCSolution(
            u0=u_plan[0].copy(),
            x_plan=x_plan,
            u_plan=u_plan,
            ok=ok,
            status="feasible plan" if ok else ("infeasible plan" if finite else "not finite"),
            iterations=0,
            solve_seconds=0.0,
            cost=cost if finite else np.nan,
            max_violation=viol if finite else np.inf,
        )

    def _assess(self, x0: np.ndarray, u: np.ndarray, terms: tuple):
        """``(plan, L'U + L^-1 q or None)`` of the flat inputs ``u`` from a checked ``x0``
        (``terms = _x0_terms(x0)``), from the condensed matrices: the states ``x = Phi x0
        + Gamma U``, the rows ``G U <= w`` (the same rows as :meth:`evaluate`'s, in their
        units) and ``J(U) = x0'P0 x0 + 1/2 ||L'U + L^-1 q||^2`` (P0: finite-horizon
        Riccati; exact, both terms nonnegative).  It agrees with :meth:`evaluate` to
        round-off (tested) in a few products instead of a loop."""
        d = self.data
        a, w = terms
        u_plan = u.reshape(d.N, d.m)
        if not math.isfinite(u.sum()):
            x_plan = np.full((d.N + 1, d.n), np.nan)
            x_plan[0] = x0
            return self._solution(x_plan, u_plan, np.nan, np.inf), None
        g = self._gu @ u
        x_plan = (a[self._sl_x] + g[self._sl_gx]).reshape(d.N + 1, d.n)
        s = g[self._sl_lt] + a[self._sl_lq]
        c = a[self._sl_free]
        cost = float(c @ c) + 0.5 * float(s @ s)
        viol = max(0.0, float((g[self._sl_g] - w).max()))
        return self._solution(x_plan, u_plan, cost, viol), s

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
        if np.isfinite(sol.u_plan).all():  # judged by the direct evaluation (independent)
            ev = self.evaluate(x0, sol.u_plan)
            sol.x_plan, sol.cost, sol.max_violation = ev.x_plan, ev.cost, ev.max_violation
            sol.ok = sol.ok and ev.ok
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
