"""The QP of eq. (14) as bench.mpc_step's peers and reference see it, built from the
bundle's data and not from ``ROMPC``'s matrices: the sparse formulation (states as
variables), the condensed one derived from it, the stage shift of a warm start, and the
Clarabel reference at tolerance 1e-10."""

from __future__ import annotations

import os

# single-threaded BLAS for the small dense products (measured: threads only add overhead
# at these sizes; set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rompc_core.mpc import MPCData

# 1e-10: with the QP's rows between samples (2,402 rows) Clarabel at 1e-12 stalled
# ("InsufficientProgress", primal residual 3.5e-10) on 98 of the 1600 states; at 1e-10
# it solves all, far inside the 1e-6 objective target it judges
REF_TOL = 1e-10


# --------------------------------------------------------- sparse formulation
class SparseQP:
    """Eq. (14) with the states as variables, built from the data alone:
    ``z = [x_1 .. x_N, u_0 .. u_{N-1}]``, ``min 1/2 z'Hz + const`` s.t. the dynamics
    (equality rows, right-hand side ``A x0`` in the first block) and the rows."""

    def __init__(self, d: MPCData) -> None:
        n, m, N = d.n, d.m, d.N
        self.d, self.nx = d, N * n
        self.hess = sp.block_diag(
            [sp.kron(sp.eye(N - 1), 2.0 * d.Q), 2.0 * d.P, sp.kron(sp.eye(N), 2.0 * d.R)],
            format="csc",
        )
        dyn = sp.hstack([sp.eye(N * n) - sp.kron(sp.eye(N, k=-1), d.A), -sp.kron(sp.eye(N), d.B)])
        p_x, p_u, p_f = d.hx.shape[0], d.hu.shape[0], d.Gf.shape[0]
        state = sp.hstack([sp.kron(sp.eye(N - 1, N), d.hx), sp.csc_matrix(((N - 1) * p_x, N * m))])
        inputs = sp.hstack([sp.csc_matrix((N * p_u, N * n)), sp.kron(sp.eye(N), d.hu)])
        term = sp.hstack([sp.csc_matrix((p_f, (N - 1) * n)), d.Gf, sp.csc_matrix((p_f, N * m))])
        blocks = [dyn, state, inputs, term]
        rhs = [np.tile(d.hx_rhs, N - 1), np.tile(d.hu_rhs, N), d.gf]
        # between samples, stage i: hx (A_s x_i + B_s u_i) <= hx_rhs (x_0 = x0 in the bound)
        hxa = [d.hx @ a_s for a_s in d.sub_A] if d.n_sub else []
        hxb = [d.hx @ b_s for b_s in d.sub_B] if d.n_sub else []
        self.sub_x0 = np.vstack(hxa) if hxa else np.zeros((0, n))
        if hxa:
            x_part = sp.block_diag(
                [sp.csc_matrix((len(hxa) * p_x, 0))] + [np.vstack(hxa)] * (N - 1)
            )
            x_part = sp.hstack([x_part, sp.csc_matrix((x_part.shape[0], N * n - x_part.shape[1]))])
            blocks.append(sp.hstack([x_part, sp.kron(sp.eye(N), np.vstack(hxb))]))
            rhs.append(np.tile(d.hx_rhs, len(hxa) * N))
        self.rows = sp.vstack(blocks, format="csc")
        self.rhs = np.concatenate(rhs)
        self.n_eq = N * n
        # (first row, rows, rows per stage) of the per-stage blocks of the inequality rows
        # (states i = 1..N-1, inputs i = 0..N-1, [terminal], between samples i = 0..N-1)
        self.stage_blocks = [(0, (N - 1) * p_x, p_x), ((N - 1) * p_x, N * p_u, p_u)]
        if hxa:
            p_s = len(hxa) * p_x
            self.stage_blocks.append(((N - 1) * p_x + N * p_u + p_f, N * p_s, p_s))

    def bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        eq = np.zeros(self.n_eq)
        eq[: self.d.n] = self.d.A @ x0
        up = self.rhs.copy()
        k = self.sub_x0.shape[0]  # stage 0 between samples: the last block's first rows
        if k:
            start = up.size - self.d.N * k
            up[start : start + k] -= self.sub_x0 @ x0
        return (
            np.concatenate([eq, np.full(self.rhs.size, -np.inf)]),
            np.concatenate([eq, up]),
        )

    def inputs(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z[self.nx :], dtype=float).reshape(self.d.N, self.d.m)

    def shifted(self, z: np.ndarray) -> np.ndarray:
        """The plan ``z`` one stage on (the closed loop's next x0 is its x_1), completed
        with ``u = K_t x_N`` (zero without ``K_t``) and ``x_{N+1} = A x_N + B u``."""
        d = self.d
        x = np.asarray(z[: self.nx]).reshape(d.N, d.n)
        u = self.inputs(z)
        u_last = d.K_t @ x[-1] if d.K_t is not None else np.zeros(d.m)
        x_last = d.A @ x[-1] + d.B @ u_last
        return np.concatenate([x[1:].ravel(), x_last, u[1:].ravel(), u_last])


class CondensedQP:
    """Eq. (14) with the states eliminated, derived here from :class:`SparseQP` (not from
    ``ROMPC``'s matrices): ``x = Gamma U + Phi x0``, ``min 1/2 U'H U + (F x0)'U`` s.t.
    ``G U <= w0 - Wx x0`` (dense: 40 variables, the 2,402 rows)."""

    def __init__(self, qp: SparseQP) -> None:
        d, nx, neq = qp.d, qp.nx, qp.n_eq
        self.qp, self.d = qp, d
        dyn = qp.rows[:neq]  # [I - A_shift, -B_blocks] z = [A x0; 0 ..]
        e0 = np.zeros((nx, d.n))
        e0[: d.n] = d.A
        lu = spla.splu(dyn[:, :nx].tocsc())
        self.gamma = lu.solve(-dyn[:, nx:].toarray())
        self.phi = lu.solve(e0)
        hx, hu = qp.hess[:nx, :nx], qp.hess[nx:, nx:].toarray()
        hess = self.gamma.T @ (hx @ self.gamma) + hu
        self.hess = 0.5 * (hess + hess.T)
        self.lin = self.gamma.T @ (hx @ self.phi)  # q = lin @ x0
        ineq = qp.rows[neq:]
        cx, cu = ineq[:, :nx], ineq[:, nx:]
        self.g = np.ascontiguousarray(cx @ self.gamma + cu.toarray())
        self.w0 = qp.bounds(np.zeros(d.n))[1][neq:]
        # the x0 part of the bounds (the rows between samples of stage 0), by linearity
        bound_x0 = np.column_stack([self.w0 - qp.bounds(col)[1][neq:] for col in np.eye(d.n)])
        self.wx = cx @ self.phi + bound_x0  # w(x0) = w0 - wx x0
        self.stage_blocks = qp.stage_blocks

    def terms(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, w)`` at ``x0``."""
        return self.lin @ x0, self.w0 - self.wx @ x0

    def shifted(self, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """Inputs ``u`` (N, m) from ``x0`` one stage on, completed with ``K_t x_N``."""
        d = self.d
        x_n = (self.gamma[-d.n :] @ u.ravel()) + self.phi[-d.n :] @ x0
        u_last = d.K_t @ x_n if d.K_t is not None else np.zeros(d.m)
        return np.concatenate([u.ravel()[d.m :], u_last])


def shift_duals(y: np.ndarray, blocks, offset: int = 0, keep_last=()) -> np.ndarray:
    """Multipliers ``y`` one stage on: each per-stage block of rows (``blocks``, starting at
    ``offset``) takes the next stage's, its last stage zero (kept for the blocks whose
    index is in ``keep_last``); the other rows keep theirs."""
    y = np.array(y, dtype=float)
    for k, (start, size, step) in enumerate(blocks):
        seg = y[offset + start : offset + start + size]
        if size > step:
            seg[:-step] = seg[step:].copy()
        if k not in keep_last:
            seg[-step:] = 0.0
    return y


class ClarabelReference:
    """The reference: Clarabel's interior-point method on :class:`SparseQP` (built from
    the data, not from ``ROMPC``'s matrices), gap and feasibility tolerances 1e-10; every
    state solved from Clarabel's default start (only ``b`` is updated, no warm start)."""

    name = "Clarabel IPM, sparse QP, tol 1e-10 (reference)"

    def __init__(self, qp: SparseQP) -> None:
        import clarabel

        self.qp = qp
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False  # keeps every row, so b can be updated
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            setattr(st, key, REF_TOL)
        st.max_iter = 500
        _, up = qp.bounds(np.zeros(qp.d.n))
        cones = [clarabel.ZeroConeT(qp.n_eq), clarabel.NonnegativeConeT(qp.rhs.size)]
        hess = sp.triu(qp.hess, format="csc")
        self.solver = clarabel.DefaultSolver(
            hess, np.zeros(hess.shape[0]), qp.rows.tocsc(), up, cones, st
        )

    def solve(self, x0: np.ndarray) -> np.ndarray:
        _, up = self.qp.bounds(x0)  # A z + s = b, s in {0} x R+
        self.solver.update(b=up)
        sol = self.solver.solve()
        if str(sol.status) != "Solved":
            raise RuntimeError(f"Clarabel reference: status {sol.status}")
        return self.qp.inputs(np.array(sol.x))
