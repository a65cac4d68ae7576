"""The peers of bench.mpc_step, each configured as its own experts would for a
parametric QP solved over and over (the bench's docstring says how each is tuned and
timed): OSQP (condensed and sparse), Clarabel, PIQP (dense and sparse), qpOASES and
HPIPM through CasADi, our previous OSQP backend, and do-mpc with IPOPT."""

from __future__ import annotations

import os

# single-threaded BLAS for the small dense products (measured: threads only add overhead
# at these sizes; set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from bench.qp_forms import CondensedQP, SparseQP, shift_duals
from rompc_core.mpc import ROMPC, MPCData


# ------------------------------------------------------------------- the peers
class Peer:
    """A peer: ``solve(x0)`` returns the plan's inputs (N, m), NaN when there is none;
    ``reset()`` forgets the previous solution (the first QP of a scenario is solved cold).
    ``warm``: the solve starts from the previous one (the bench then solves the state
    before each timed one first); ``statuses`` counts the solver's outcomes."""

    warm = False

    def __init__(self) -> None:
        self.statuses: dict[str, int] = {}

    def reset(self) -> None:
        pass

    def solve(self, x0: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _count(self, status: str) -> None:
        self.statuses[status] = self.statuses.get(status, 0) + 1

    def _none(self) -> np.ndarray:
        return np.full((self.d.N, self.d.m), np.nan)


def _osqp_settings(tol: float) -> dict:
    """OSQP as its documentation advises for MPC: polishing on (the exact active-set
    solution once the rows are identified), ``eps_abs = eps_rel = tol``, adaptive rho
    (OSQP's default), termination checked every 5 iterations (warm-started solves
    converge in a few), an iteration limit that does not bind."""
    return {
        "eps_abs": tol,
        "eps_rel": tol,
        "polishing": True,
        "polish_refine_iter": 10,
        "adaptive_rho": True,
        "check_termination": 5,
        "max_iter": 1_000_000,
        "warm_starting": True,
        "verbose": False,
    }


class OsqpCondensed(Peer):
    """OSQP on :class:`CondensedQP`: per solve ``q`` and ``u`` updated; warm start from the
    previous solution shifted by one stage (primal and dual)."""

    name = "OSQP 1.1, condensed"
    formulation = "condensed (40 variables, 2,402 dense rows)"
    warm_start = "previous solution shifted one stage (x and y)"
    tol_name, ladder = "eps_abs = eps_rel", (1e-6, 1e-7, 1e-8, 1e-9, 1e-10)
    warm = True

    def __init__(self, cqp: CondensedQP, tol: float) -> None:
        import osqp

        super().__init__()
        self.cqp, self.d = cqp, cqp.d
        self.prob = osqp.OSQP()
        self.prob.setup(
            P=sp.triu(sp.csc_matrix(cqp.hess), format="csc"),
            q=np.zeros(cqp.hess.shape[0]),
            A=sp.csc_matrix(cqp.g),
            l=np.full(cqp.g.shape[0], -np.inf),
            u=cqp.w0.copy(),
            **_osqp_settings(tol),
        )
        self.last = None

    def reset(self) -> None:
        self.last = None
        self.prob.warm_start(x=np.zeros(self.prob.n), y=np.zeros(self.prob.m))

    def solve(self, x0: np.ndarray) -> np.ndarray:
        q, w = self.cqp.terms(x0)
        self.prob.update(q=q, u=w)
        if self.last is not None:
            u_prev, y_prev, x_prev = self.last
            self.prob.warm_start(
                x=self.cqp.shifted(u_prev, x_prev), y=shift_duals(y_prev, self.cqp.stage_blocks)
            )
        res = self.prob.solve(raise_error=False)
        self._count(f"{res.info.status}, polish {res.info.status_polish}")
        if res.x is None or not np.all(np.isfinite(res.x)):
            self.last = None
            return self._none()
        u = np.array(res.x).reshape(self.d.N, self.d.m)
        self.last = (u, np.array(res.y), x0)
        return u


class OsqpSparse(Peer):
    """OSQP on :class:`SparseQP` with the states scaled by ``sqrt(diag P)`` (the Hessian
    spans 1e-7 .. 2e5 unscaled, and ADMM needs ~50x fewer iterations scaled), per solve
    ``l`` and ``u`` updated; warm start from the previous plan shifted by one stage."""

    name = "OSQP 1.1, sparse"
    formulation = "sparse (states as variables, scaled)"
    warm_start = "previous solution shifted one stage (x and y)"
    tol_name, ladder = "eps_abs = eps_rel", (1e-9, 1e-10)
    warm = True

    def __init__(self, qp: SparseQP, tol: float) -> None:
        import osqp

        super().__init__()
        self.qp, self.d = qp, qp.d
        diag_p = np.clip(np.diag(qp.d.P), 0.0, None)
        s_x = np.sqrt(np.maximum(diag_p, 1e-12 * max(float(diag_p.max()), 1e-300)))
        self.scale = np.concatenate([np.tile(s_x, qp.d.N), np.ones(qp.d.N * qp.d.m)])
        inv = sp.diags(1.0 / self.scale)
        lo, up = qp.bounds(np.zeros(qp.d.n))
        self.prob = osqp.OSQP()
        self.prob.setup(
            P=sp.triu(inv @ qp.hess @ inv, format="csc"),
            q=np.zeros(qp.hess.shape[0]),
            A=sp.csc_matrix(qp.rows @ inv),
            l=lo,
            u=up,
            **_osqp_settings(tol),
        )
        self.last = None

    def reset(self) -> None:
        self.last = None
        self.prob.warm_start(x=np.zeros(self.prob.n), y=np.zeros(self.prob.m))

    def solve(self, x0: np.ndarray) -> np.ndarray:
        lo, up = self.qp.bounds(x0)
        self.prob.update(l=lo, u=up)
        if self.last is not None:
            z_prev, y_prev = self.last
            y = shift_duals(y_prev, self.qp.stage_blocks, offset=self.qp.n_eq)
            y = shift_duals(y, [(0, self.qp.n_eq, self.d.n)], keep_last=(0,))
            self.prob.warm_start(x=self.scale * self.qp.shifted(z_prev), y=y)
        res = self.prob.solve(raise_error=False)
        self._count(f"{res.info.status}, polish {res.info.status_polish}")
        if res.x is None or not np.all(np.isfinite(res.x)):
            self.last = None
            return self._none()
        z = np.array(res.x) / self.scale
        self.last = (z, np.array(res.y))
        return self.qp.inputs(z)


class ClarabelPeer(Peer):
    """Clarabel's interior point (no warm start: Clarabel has none), the problem set up
    once with presolve off so that only the right-hand side (and ``q``) is updated."""

    tol_name, ladder = "tol_gap_abs/rel = tol_feas = tol_ktratio", (1e-6, 1e-8, 1e-10)
    warm_start = "none (Clarabel has no warm start)"

    def __init__(self, qp: SparseQP, cqp: CondensedQP, condensed: bool, tol: float) -> None:
        import clarabel

        super().__init__()
        self.qp, self.cqp, self.d, self.condensed = qp, cqp, qp.d, condensed
        self.name = "Clarabel 0.11, " + ("condensed" if condensed else "sparse")
        self.formulation = "condensed (dense rows)" if condensed else "sparse (states as variables)"
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            setattr(st, key, min(tol, 1e-6) if key == "tol_ktratio" else tol)
        st.max_iter = 500
        if condensed:
            hess, a_mat, b = sp.csc_matrix(cqp.hess), sp.csc_matrix(cqp.g), cqp.w0.copy()
            cones = [clarabel.NonnegativeConeT(cqp.g.shape[0])]
        else:
            hess, a_mat, b = qp.hess, qp.rows.tocsc(), qp.bounds(np.zeros(qp.d.n))[1]
            cones = [clarabel.ZeroConeT(qp.n_eq), clarabel.NonnegativeConeT(qp.rhs.size)]
        hess = sp.triu(hess, format="csc")
        self.solver = clarabel.DefaultSolver(hess, np.zeros(hess.shape[0]), a_mat, b, cones, st)

    def solve(self, x0: np.ndarray) -> np.ndarray:
        if self.condensed:
            q, w = self.cqp.terms(x0)
            self.solver.update(q=q, b=w)
        else:
            self.solver.update(b=self.qp.bounds(x0)[1])
        sol = self.solver.solve()
        self._count(str(sol.status))
        x = np.array(sol.x)
        if not np.all(np.isfinite(x)) or str(sol.status) not in ("Solved", "AlmostSolved"):
            return self._none()
        return x.reshape(self.d.N, self.d.m) if self.condensed else self.qp.inputs(x)


class PiqpPeer(Peer):
    """PIQP's proximal interior point (no warm start: PIQP has none): the dense backend on
    :class:`CondensedQP`, or the sparse multistage backend (PIQP's KKT solver for
    optimal-control problems) on the sparse QP with the variables in stage order
    ``u_0, x_1, u_1, .., x_N``; only ``c``/``b``/``h_u`` are updated per solve."""

    tol_name, ladder = "eps_abs = eps_rel = eps_duality_gap_abs/rel", (1e-4, 1e-6, 1e-8, 1e-10)
    warm_start = "none (PIQP has no warm start)"

    def __init__(self, qp: SparseQP, cqp: CondensedQP, dense: bool, tol: float) -> None:
        import piqp

        super().__init__()
        self.qp, self.cqp, self.d, self.dense = qp, cqp, qp.d, dense
        self.name = "PIQP 0.7, " + ("dense" if dense else "sparse multistage")
        self.formulation = (
            "condensed (dense backend)" if dense else "sparse, stage order (multistage KKT)"
        )
        solver = piqp.DenseSolver() if dense else piqp.SparseSolver()
        st = solver.settings
        st.eps_abs = st.eps_rel = st.eps_duality_gap_abs = st.eps_duality_gap_rel = tol
        st.max_iter = 500
        if dense:
            solver.setup(cqp.hess, np.zeros(cqp.hess.shape[0]), None, None, cqp.g, None, cqp.w0)
        else:
            st.kkt_solver = piqp.KKTSolver.sparse_multistage
            d, neq = qp.d, qp.n_eq
            order = np.concatenate(
                [
                    np.concatenate([qp.nx + k * d.m + np.arange(d.m), k * d.n + np.arange(d.n)])
                    for k in range(d.N)
                ]
            )  # new variable j is old variable order[j]
            self.back = np.argsort(order)
            hess = sp.csc_matrix(qp.hess)[order][:, order]
            rows = qp.rows.tocsc()[:, order]
            up = qp.bounds(np.zeros(d.n))[1]
            solver.setup(
                sp.csc_matrix(hess),
                np.zeros(hess.shape[0]),
                sp.csc_matrix(rows[:neq]),
                up[:neq],
                sp.csc_matrix(rows[neq:]),
                None,
                up[neq:],
            )
        self.solver = solver

    def solve(self, x0: np.ndarray) -> np.ndarray:
        if self.dense:
            q, w = self.cqp.terms(x0)
            self.solver.update(c=q, h_u=w)
        else:
            up = self.qp.bounds(x0)[1]
            neq = self.qp.n_eq
            self.solver.update(b=up[:neq], h_u=up[neq:])
        status = self.solver.solve()
        self._count(str(status).replace("Status.", ""))
        x = np.array(self.solver.result.x)  # a copy: PIQP reuses its buffer
        if not np.all(np.isfinite(x)):
            return self._none()
        if self.dense:
            return x.reshape(self.d.N, self.d.m)
        return self.qp.inputs(x[self.back])


class CasadiQpoases(Peer):
    """qpOASES (online active set) through CasADi's ``conic`` plugin on
    :class:`CondensedQP`, dense, Hessian declared positive definite: after the first solve
    CasADi calls qpOASES' ``hotstart``, which starts from the previous working set (the
    method's homotopy along the parameter change, what qpOASES is built for)."""

    name = "qpOASES 3.2 (CasADi 3.8 plugin)"
    formulation = "condensed (dense)"
    warm_start = "hotstart from the previous working set"
    tol_name, ladder = "terminationTolerance (qpOASES default)", (None,)
    warm = True

    def __init__(self, cqp: CondensedQP, tol=None) -> None:
        import casadi as ca

        super().__init__()
        self.ca, self.cqp, self.d = ca, cqp, cqp.d
        self.h, self.a = ca.DM(cqp.hess), ca.DM(cqp.g)
        self.reset()

    def reset(self) -> None:  # a fresh instance: the next solve is qpOASES' cold init
        self.fun = self.ca.conic(
            "qpoases",
            "qpoases",
            {"h": self.h.sparsity(), "a": self.a.sparsity()},
            {
                "printLevel": "none",
                "hessian_type": "posdef",
                "nWSR": 100_000,
                "error_on_fail": False,
            },
        )

    def solve(self, x0: np.ndarray) -> np.ndarray:
        q, w = self.cqp.terms(x0)
        res = self.fun(h=self.h, g=q, a=self.a, lba=-np.inf, uba=w)
        self._count(str(self.fun.stats()["return_status"]))
        x = np.array(res["x"]).ravel()
        if not self.fun.stats()["success"] or not np.all(np.isfinite(x)):
            return self._none()
        return x.reshape(self.d.N, self.d.m)


class CasadiHpipm(Peer):
    """HPIPM (Riccati-based interior point for optimal-control QPs) through CasADi's
    ``conic`` plugin on the OCP form: variables ``x_0, u_0, x_1, .., x_N`` (x_0 fixed by its
    bounds), per stage the dynamics then the stage's rows (states, inputs, between
    samples), the terminal set on x_N; the stage structure given explicitly.  HPIPM's
    warm start from the previous solution (``warm_start`` 1), mode ``balance``; its
    residual tolerances ``res_g/b/d/m_max`` are absolute."""

    name = "HPIPM (CasADi 3.8 plugin)"
    formulation = "OCP stages (Riccati)"
    warm_start = "previous solution (HPIPM warm_start 1)"
    tol_name, ladder = "res_g/b/d/m_max", (1e-2, 1e-4, 1e-6, 1e-8)
    warm = True

    def __init__(self, d: MPCData, tol: float) -> None:
        import casadi as ca

        super().__init__()
        self.d = d
        n, m, N = d.n, d.m, d.N
        nv = N * (n + m) + n
        xs = [slice(k * (n + m), k * (n + m) + n) for k in range(N + 1)]
        us = [slice(k * (n + m) + n, (k + 1) * (n + m)) for k in range(N)]
        hess = np.zeros((nv, nv))
        rows, lower, upper, n_g = [], [], [], []
        sub = [(d.hx @ a_s, d.hx @ b_s) for a_s, b_s in zip(d.sub_A, d.sub_B, strict=True)] if d.n_sub else []  # fmt: skip
        for k in range(N):
            hess[xs[k], xs[k]], hess[us[k], us[k]] = 2.0 * d.Q, 2.0 * d.R
            dyn = np.zeros((n, nv))
            dyn[:, xs[k]], dyn[:, us[k]], dyn[:, xs[k + 1]] = d.A, d.B, -np.eye(n)
            rows.append(dyn)
            lower.append(np.zeros(n))
            upper.append(np.zeros(n))
            stage, rhs = [], []
            if k:
                r = np.zeros((d.hx.shape[0], nv))
                r[:, xs[k]] = d.hx
                stage.append(r)
                rhs.append(d.hx_rhs)
            r = np.zeros((d.hu.shape[0], nv))
            r[:, us[k]] = d.hu
            stage.append(r)
            rhs.append(d.hu_rhs)
            for hxa, hxb in sub:
                r = np.zeros((d.hx.shape[0], nv))
                r[:, xs[k]], r[:, us[k]] = hxa, hxb
                stage.append(r)
                rhs.append(d.hx_rhs)
            rows.extend(stage)
            upper.extend(rhs)
            lower.extend(np.full(v.size, -np.inf) for v in rhs)
            n_g.append(sum(v.size for v in rhs))
        hess[xs[N], xs[N]] = 2.0 * d.P
        r = np.zeros((d.Gf.shape[0], nv))
        r[:, xs[N]] = d.Gf
        rows.append(r)
        upper.append(d.gf)
        lower.append(np.full(d.gf.size, -np.inf))
        n_g.append(d.gf.size)
        self.h = ca.DM(sp.csc_matrix(hess))
        self.a = ca.DM(sp.csc_matrix(np.vstack(rows)))
        self.lba, self.uba = np.concatenate(lower), np.concatenate(upper)
        self.lbx, self.ubx = np.full(nv, -np.inf), np.full(nv, np.inf)
        self.u_idx = np.concatenate([np.arange(nv)[s] for s in us])
        self.fun = ca.conic(
            "hpipm",
            "hpipm",
            {"h": self.h.sparsity(), "a": self.a.sparsity()},
            {
                "N": N,
                "nx": [n] * (N + 1),
                "nu": [m] * N + [0],
                "ng": n_g,
                "error_on_fail": False,
                "hpipm": {
                    "mode": "balance",
                    "iter_max": 500,
                    "res_g_max": tol,
                    "res_b_max": tol,
                    "res_d_max": tol,
                    "res_m_max": tol,
                    "warm_start": 1,
                },
            },
        )
        self.g0 = np.zeros(nv)
        self.last = None

    def reset(self) -> None:
        self.last = None

    def solve(self, x0: np.ndarray) -> np.ndarray:
        n = self.d.n
        self.lbx[:n] = x0
        self.ubx[:n] = x0
        args = {"h": self.h, "g": self.g0, "a": self.a, "lba": self.lba, "uba": self.uba}
        args.update(lbx=self.lbx, ubx=self.ubx)
        if self.last is not None:
            args.update(x0=self.last["x"], lam_a0=self.last["lam_a"], lam_x0=self.last["lam_x"])
        res = self.fun(**args)
        stats = self.fun.stats()
        self._count(f"return status {stats['return_status']}")
        x = np.array(res["x"]).ravel()
        if not np.all(np.isfinite(x)):
            self.last = None
            return self._none()
        self.last = res
        return x[self.u_idx].reshape(self.d.N, self.d.m)


class RompcOsqp(Peer):
    """Our previous default backend, ``ROMPC(solver="osqp")`` (condensed ADMM + KKT step)."""

    name = "ROMPC osqp backend (ADMM + KKT step)"
    formulation = "condensed"
    warm_start = "previous solution shifted one stage (ROMPC's own)"
    tol_name, ladder = "eps 1e-6 + certified KKT step (fixed)", (None,)
    warm = True

    def __init__(self, d: MPCData, tol=None) -> None:
        super().__init__()
        self.d = d
        self.reset()

    def reset(self) -> None:
        self.mpc = ROMPC(self.d, solver="osqp")

    def solve(self, x0: np.ndarray) -> np.ndarray:
        sol = self.mpc.solve(x0)
        self._count("ok" if sol.ok else sol.status)
        return sol.u_plan


class DoMpc(Peer):
    """do-mpc 5.1 MPC on a linear discrete model with the same weights, horizon and rows;
    IPOPT through CasADi.  The state and input boxes are do-mpc bounds, the rows between
    samples a do-mpc nonlinear constraint on every stage (they are per stage), and the
    terminal set a constraint on x_N alone, added the way do-mpc documents for constraints
    it has no API for (``prepare_nlp``, append to ``nlp_cons``, ``create_nlp``).  IPOPT
    as for a QP: constant Hessian and Jacobians declared, ``bound_relax_factor`` 0 (by
    default IPOPT relaxes every bound by 1e-8, which shows as a 1e-8 violation), its
    warm-start point (do-mpc passes the previous primal-dual solution), ``tol`` from the
    ladder."""

    name = "do-mpc 5.1 (IPOPT)"
    formulation = "NLP, states as variables (CasADi SX)"
    warm_start = "previous primal-dual solution (do-mpc) + IPOPT warm_start_init_point"
    tol_name, ladder = "ipopt.tol", (1e-2, 1e-4, 1e-6, 1e-8, 1e-10)
    warm = True

    def __init__(self, d: MPCData, dt: float, tol: float) -> None:
        import warnings

        # do-mpc's optional features (ONNX, OPC UA, PyTorch) announce themselves on import
        warnings.filterwarnings("ignore", category=UserWarning, module="do_mpc")
        warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
        import casadi as ca
        import do_mpc

        super().__init__()
        self.d = d
        n, m, N = d.n, d.m, d.N
        p_x, p_u = d.hx.shape[0] // 2, d.hu.shape[0] // 2
        box_x = np.vstack([np.eye(p_x, n), -np.eye(p_x, n)])
        box_u = np.vstack([np.eye(p_u, m), -np.eye(p_u, m)])
        if not (np.array_equal(d.hx, box_x) and np.array_equal(d.hu, box_u)):
            raise ValueError("do-mpc peer: hx and hu must be +-identity boxes (as in the bundle)")
        if not (
            np.array_equal(d.hx_rhs[:p_x], d.hx_rhs[p_x:])
            and np.array_equal(d.hu_rhs[:p_u], d.hu_rhs[p_u:])
        ):
            raise ValueError("do-mpc peer: the boxes must be symmetric")
        model = do_mpc.model.Model("discrete", "SX")
        x = model.set_variable("_x", "x", shape=(n, 1))
        u = model.set_variable("_u", "u", shape=(m, 1))
        model.set_rhs("x", ca.DM(d.A) @ x + ca.DM(d.B) @ u)
        model.set_expression("stage", x.T @ ca.DM(d.Q) @ x + u.T @ ca.DM(d.R) @ u)
        model.set_expression("terminal", x.T @ ca.DM(d.P) @ x)
        between = [ca.DM(d.hx @ a_s) @ x + ca.DM(d.hx @ b_s) @ u - ca.DM(d.hx_rhs)
                   for a_s, b_s in zip(d.sub_A, d.sub_B, strict=True)] if d.n_sub else []  # fmt: skip
        if between:
            model.set_expression("between_rows", ca.vertcat(*between))
        model.setup()
        ctl = do_mpc.controller.MPC(model)
        ctl.settings.n_horizon = N
        ctl.settings.t_step = dt
        ctl.settings.store_full_solution = False
        ctl.settings.nlpsol_opts = {
            "ipopt.print_level": 0,
            "print_time": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": tol,
            "ipopt.max_iter": 3000,
            "ipopt.bound_relax_factor": 0.0,
            "ipopt.hessian_constant": "yes",
            "ipopt.jac_c_constant": "yes",
            "ipopt.jac_d_constant": "yes",
            "ipopt.warm_start_init_point": "yes",
            "ipopt.mu_init": 1e-6,
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
        }
        ctl.set_objective(mterm=model.aux["terminal"], lterm=model.aux["stage"])
        ctl.set_rterm(u=np.zeros((m, 1)))
        x_ub = np.full(n, np.inf)
        x_ub[:p_x] = d.hx_rhs[:p_x]
        ctl.bounds["upper", "_x", "x"], ctl.bounds["lower", "_x", "x"] = x_ub, -x_ub
        ctl.bounds["upper", "_u", "u"] = d.hu_rhs[:p_u]
        ctl.bounds["lower", "_u", "u"] = -d.hu_rhs[:p_u]
        if between:  # every stage k = 0 .. N-1, on (x_k, u_k)
            ctl.set_nl_cons("between_samples", model.aux["between_rows"], ub=0.0)
        ctl.prepare_nlp()  # X_f on x_N only
        ctl.nlp_cons.append(ca.DM(d.Gf) @ ctl.opt_x["_x", N, 0, -1])
        ctl.nlp_cons_lb.append(np.full(d.gf.size, -np.inf))
        ctl.nlp_cons_ub.append(d.gf)
        ctl.create_nlp()
        self.ctl, self.N, self.started = ctl, N, False
        self.rows = int(ctl.nlp_cons.shape[0])  # equality (x0, dynamics) + inequality rows

    def reset(self) -> None:
        self.started = False

    def solve(self, x0: np.ndarray) -> np.ndarray:
        if not self.started:  # do-mpc's initial guess: x0 at every stage, u = 0
            self.ctl.x0 = x0
            self.ctl.set_initial_guess()
            self.started = True
        self.ctl.make_step(x0.reshape(-1, 1))
        self._count(str(self.ctl.solver_stats["return_status"]))
        if not self.ctl.solver_stats["success"]:
            return self._none()
        opt = self.ctl.opt_x_num
        return np.array([np.asarray(opt["_u", k, 0]).ravel() for k in range(self.N)])


# key: (factory(ctx, tol) with ctx.qp, ctx.cqp, ctx.d, ctx.dt; class; default stride; the
# module it needs, else the peer is skipped and named)
PEERS: dict[str, tuple[Callable, type, int, str]] = {
    "osqp-condensed": (lambda c, tol: OsqpCondensed(c.cqp, tol), OsqpCondensed, 1, "osqp"),
    "osqp-sparse": (lambda c, tol: OsqpSparse(c.qp, tol), OsqpSparse, 40, "osqp"),
    "clarabel-sparse": (
        lambda c, tol: ClarabelPeer(c.qp, c.cqp, False, tol),
        ClarabelPeer,
        10,
        "clarabel",
    ),
    "clarabel-condensed": (
        lambda c, tol: ClarabelPeer(c.qp, c.cqp, True, tol),
        ClarabelPeer,
        10,
        "clarabel",
    ),
    "piqp-dense": (lambda c, tol: PiqpPeer(c.qp, c.cqp, True, tol), PiqpPeer, 1, "piqp"),
    "piqp-multistage": (lambda c, tol: PiqpPeer(c.qp, c.cqp, False, tol), PiqpPeer, 2, "piqp"),
    "qpoases": (lambda c, tol: CasadiQpoases(c.cqp, tol), CasadiQpoases, 1, "casadi"),
    "hpipm": (lambda c, tol: CasadiHpipm(c.d, tol), CasadiHpipm, 4, "casadi"),
    "rompc-osqp": (lambda c, tol: RompcOsqp(c.d, tol), RompcOsqp, 1, "osqp"),
    "do-mpc": (lambda c, tol: DoMpc(c.d, c.dt, tol), DoMpc, 40, "do_mpc"),
}
# the default run (~5 min on 2 cores); ``--peers all`` adds OSQP on the sparse form, whose
# calibration and timed pass take ~10 min on their own (3 s a state at eps 1e-10)
DEFAULT_PEERS = [key for key in PEERS if key != "osqp-sparse"]
