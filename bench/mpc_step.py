"""Benchmark of the MPC step (issue 5 item 1): one QP of eq. (14) per nominal state that
scenarios A and B visit, in closed-loop order, our step against peers in the same run.

    .venv/bin/python -m bench.mpc_step                 # default bundle, every state
    .venv/bin/python -m bench.mpc_step --dompc-stride 40 --repeats 5

Steps (default controller bundle ``out/controller_bundle.npz``: 26-state ROM, N = 20,
m = 2, 536 inequality rows of which 228 terminal):

1. the reference simulator flies scenarios A and B (40 s after t = 0, no disturbance or
   noise) and records the nominal state x_bar at every QP (800 + 800 states);
2. **our step** (``ROMPC(...).solve``, default backend DAQP) runs once over both sequences
   untimed (warm-up), then ``--repeats`` times timed, a fresh planner per scenario and
   pass, so the warm starts are the closed loop's; once at normal priority and, when the
   process may (root or CAP_SYS_NICE), once at SCHED_FIFO priority (``--rt-priority``),
   the way a control node is deployed (with a 0.2 ms pause between solves, untimed, so the
   kernel's real-time throttling does not stop the process).  Wall time per call (``perf_counter``) and the
   thread's CPU time (``thread_time``): the difference is time the process was not
   running (preemption by other processes on the 2-core machine);
3. exactness on every state: violation (:meth:`ROMPC.evaluate`, independent of the
   solver's matrices) and the objective relative to a high-accuracy reference: Clarabel's
   interior-point method, tolerances 1e-10, on the sparse formulation (states as
   variables) built here from the data, not from ``ROMPC``'s matrices.  ``ROMPC.reference_solve`` (OSQP at
   eps 1e-10, ~0.2-0.4 s a state) checks every ``--ref-stride``-th state as well;
4. peers, each on the same QP from the same states in the same order: plain sparse OSQP
   (states as variables, OSQP 1.1 default settings, ``verbose`` off, its own warm start;
   ~1 s a state, so every ``--osqp-stride``-th state),
   our previous backend (``ROMPC(solver="osqp")``, ADMM + KKT step), and the do-mpc MPC
   toolbox (linear discrete model, same weights, horizon and boxes; the terminal set as a
   nonlinear constraint on ``A x + B u`` switched on at stage N-1 by a time-varying
   parameter; IPOPT, do-mpc defaults, printing off) on every ``--dompc-stride``-th state.

Prints a table, writes ``out/bench_mpc.json`` and the ``mpc_step_ms`` / ``mpc_peers`` keys of
``out/bench.json`` (DESIGN section 8).
"""

from __future__ import annotations

import os

# single-threaded BLAS for the small dense products (measured: threads only add overhead
# at these sizes; set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import gc
import json
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from bench.common import machine as common_machine
from bench.common import merge_bench_json
from rompc_core.assembly import mpc_data
from rompc_core.controller_bundle import load_controller_bundle
from rompc_core.mpc import ROMPC, MPCData

TARGET_MEDIAN_MS = 0.2
TARGET_MAX_MS = 1.0
TARGET_VIOLATION = 1e-7
TARGET_REL_OBJECTIVE = 1e-6
SCENARIOS = ("A", "B")
# 1e-10: with the QP's rows between samples (2,402 rows) Clarabel at 1e-12 stalled
# ("InsufficientProgress", primal residual 3.5e-10) on 98 of the 1600 states; at 1e-10
# it solves all, far inside the 1e-6 objective target it judges
REF_TOL = 1e-10
FIFO_PAUSE = 2e-4  # s between solves in the SCHED_FIFO run (the node runs at 20 Hz)


# ------------------------------------------------------------------ the states
def visited_states(bundle, duration: float) -> dict[str, np.ndarray]:
    """Nominal states x_bar at every QP of scenarios A and B (reference simulator)."""
    from offline.reports.scenario_report import fly

    out = {}
    for name in SCENARIOS:
        res = fly(bundle, name, "off", duration, 0)
        out[name] = np.array([plan[0] for plan in res.x_plan])
    return out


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


# ------------------------------------------------------------------- the peers
class OsqpPlain:
    """Plain sparse OSQP: :class:`SparseQP`, OSQP default settings (``verbose`` off)."""

    name = "OSQP sparse, default settings"

    def __init__(self, qp: SparseQP) -> None:
        import osqp

        self.qp, self.statuses = qp, {}
        self.prob = osqp.OSQP()
        lo, up = qp.bounds(np.zeros(qp.d.n))
        self.prob.setup(
            P=sp.triu(qp.hess, format="csc"),
            q=np.zeros(qp.hess.shape[0]),
            A=qp.rows,
            l=lo,
            u=up,
            verbose=False,
        )

    def solve(self, x0: np.ndarray) -> np.ndarray:
        lo, up = self.qp.bounds(x0)
        self.prob.update(l=lo, u=up)
        res = self.prob.solve(raise_error=False)
        self.statuses[str(res.info.status)] = self.statuses.get(str(res.info.status), 0) + 1
        if res.x is None or not np.all(np.isfinite(res.x)):
            return np.full((self.qp.d.N, self.qp.d.m), np.nan)
        return self.qp.inputs(res.x)


class RompcOsqp:
    """Our previous default backend, ``ROMPC(solver="osqp")`` (condensed ADMM + KKT step)."""

    name = "ROMPC osqp backend (ADMM + KKT step)"

    def __init__(self, d: MPCData) -> None:
        self.mpc = ROMPC(d, solver="osqp")

    def solve(self, x0: np.ndarray) -> np.ndarray:
        return self.mpc.solve(x0).u_plan


class DoMpc:
    """do-mpc 5.1 MPC on a linear discrete model with the same weights, horizon and rows
    (module docstring); IPOPT through CasADi, do-mpc's defaults, printing off."""

    name = "do-mpc (IPOPT)"

    def __init__(self, d: MPCData, dt: float) -> None:
        import warnings

        # do-mpc's optional features (ONNX, OPC UA, PyTorch) announce themselves on import
        warnings.filterwarnings("ignore", category=UserWarning, module="do_mpc")
        warnings.filterwarnings("ignore", category=FutureWarning, module="casadi")
        import casadi as ca
        import do_mpc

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
        last = model.set_variable("_tvp", "last")
        x_next = ca.DM(d.A) @ x + ca.DM(d.B) @ u
        model.set_rhs("x", x_next)
        model.set_expression("stage", x.T @ ca.DM(d.Q) @ x + u.T @ ca.DM(d.R) @ u)
        model.set_expression("terminal", x.T @ ca.DM(d.P) @ x)
        model.set_expression("xf_rows", ca.DM(d.Gf) @ x_next - ca.DM(d.gf))
        between = [ca.DM(d.hx @ a_s) @ x + ca.DM(d.hx @ b_s) @ u - ca.DM(d.hx_rhs)
                   for a_s, b_s in zip(d.sub_A, d.sub_B, strict=True)] if d.n_sub else []  # fmt: skip
        if between:
            model.set_expression("between_rows", ca.vertcat(*between))
        model.setup()
        ctl = do_mpc.controller.MPC(model)
        ctl.settings.n_horizon = N
        ctl.settings.t_step = dt
        ctl.settings.store_full_solution = True
        ctl.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"}
        ctl.set_objective(mterm=model.aux["terminal"], lterm=model.aux["stage"])
        ctl.set_rterm(u=np.zeros((m, 1)))
        x_ub = np.full(n, np.inf)
        x_ub[:p_x] = d.hx_rhs[:p_x]
        ctl.bounds["upper", "_x", "x"], ctl.bounds["lower", "_x", "x"] = x_ub, -x_ub
        ctl.bounds["upper", "_u", "u"] = d.hu_rhs[:p_u]
        ctl.bounds["lower", "_u", "u"] = -d.hu_rhs[:p_u]
        # X_f on x_N = A x_{N-1} + B u_{N-1}: on at stage N-1, 0 <= 0 elsewhere
        ctl.set_nl_cons("terminal_set", last * model.aux["xf_rows"], ub=0.0)
        if between:  # every stage k = 0 .. N-1, on (x_k, u_k)
            ctl.set_nl_cons("between_samples", model.aux["between_rows"], ub=0.0)
        tvp = ctl.get_tvp_template()
        tvp["_tvp", :, "last"] = 0.0
        tvp["_tvp", N - 1, "last"] = 1.0
        ctl.set_tvp_fun(lambda t_now: tvp)
        ctl.setup()
        self.ctl, self.N, self.started, self.statuses = ctl, N, False, {}

    def solve(self, x0: np.ndarray) -> np.ndarray:
        if not self.started:
            self.ctl.x0 = x0
            self.ctl.set_initial_guess()
            self.started = True
        self.ctl.make_step(x0.reshape(-1, 1))
        status = str(self.ctl.solver_stats["return_status"])
        self.statuses[status] = self.statuses.get(status, 0) + 1
        if not self.ctl.solver_stats["success"]:
            return np.full((self.N, self.ctl.model.n_u), np.nan)
        opt = self.ctl.opt_x_num
        return np.array([np.asarray(opt["_u", k, 0]).ravel() for k in range(self.N)])


# -------------------------------------------------------------------- timing
def _stats(ms: np.ndarray) -> dict:
    return {
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
        "n": int(ms.size),
    }


def time_ours(d: MPCData, states: dict, repeats: int, pause: float = 0.0) -> dict:
    """Warm-up pass, then ``repeats`` timed passes; wall and thread-CPU ms per solve.
    ``pause`` s of sleep after each solve (untimed): under SCHED_FIFO it keeps the duty
    cycle below the kernel's real-time throttling (95 % of each second), which would
    otherwise stop the process for 50 ms once a second (measured: a 53 ms max)."""
    for seq in states.values():  # warm-up
        mpc = ROMPC(d)
        for x in seq:
            mpc.solve(x)
    wall, cpu, sols, iters = [], [], [], []
    for rep in range(repeats):
        for seq in states.values():
            mpc = ROMPC(d)
            for x in seq:
                t0, c0 = time.perf_counter(), time.thread_time()
                sol = mpc.solve(x)
                cpu.append(time.thread_time() - c0)
                wall.append(time.perf_counter() - t0)
                if rep == 0:
                    sols.append(sol)
                iters.append(sol.iterations)
                if pause:
                    time.sleep(pause)
    return {
        "wall": np.array(wall) * 1e3,
        "cpu": np.array(cpu) * 1e3,
        "solutions": sols,
        "iterations": np.array(iters),
    }


def time_peer(make, states: dict, stride: int) -> tuple[np.ndarray, list, list, dict]:
    """One pass of a peer over every ``stride``-th state (closed-loop order, one instance
    per scenario, its first solve untimed as the warm-up); also its solver statuses."""
    ms, plans, x0s, statuses = [], [], [], {}
    for seq in states.values():
        peer = make()
        if hasattr(peer, "statuses"):
            peer.statuses.clear()
        sub = seq[::stride]
        peer.solve(sub[0])
        for x in sub:
            t0 = time.perf_counter()
            u = peer.solve(x)
            ms.append(time.perf_counter() - t0)
            plans.append(u)
            x0s.append(x)
        for k, v in getattr(peer, "statuses", {}).items():
            statuses[k] = statuses.get(k, 0) + v
    return np.array(ms) * 1e3, plans, x0s, statuses


def exactness(judge: ROMPC, x0s, plans, ref_cost: dict) -> dict:
    """Max violation and max |J - J_ref| / J_ref of ``plans`` (evaluated by
    :meth:`ROMPC.evaluate`, the solver-independent re-simulation)."""
    viol, rel, bad = 0.0, 0.0, 0
    for x0, u in zip(x0s, plans, strict=True):
        ev = judge.evaluate(x0, u)
        if not np.isfinite(ev.cost):
            bad += 1
            continue
        jr = ref_cost[x0.tobytes()]
        viol = max(viol, ev.max_violation)
        rel = max(rel, abs(ev.cost - jr) / max(jr, 1e-300))
    return {"max_violation": viol, "max_rel_objective": rel, "failed": bad, "n": len(plans)}


def set_fifo(priority: int) -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (PermissionError, OSError, AttributeError):
        return False


def set_normal() -> None:
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def machine() -> dict:
    """:func:`bench.common.machine` with the versions of the solvers compared here."""
    return common_machine(("numpy", "daqp", "osqp", "clarabel", "do-mpc", "casadi"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", default="out/controller_bundle.npz")
    parser.add_argument("--duration", type=float, default=40.0, help="s after t = 0")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes of our step")
    parser.add_argument("--osqp-stride", type=int, default=20, help="plain OSQP: ~1 s a state")
    parser.add_argument("--dompc-stride", type=int, default=40, help="0: skip do-mpc")
    parser.add_argument("--ref-stride", type=int, default=40, help="0: skip reference_solve")
    parser.add_argument("--rt-priority", type=int, default=10, help="0: skip the FIFO run")
    parser.add_argument("--max-states", type=int, default=0, help="per scenario (0: all)")
    parser.add_argument("--out", default="out/bench_mpc.json")
    parser.add_argument("--bench-json", default="out/bench.json")
    args = parser.parse_args(argv)
    load_start = os.getloadavg()
    bundle = load_controller_bundle(args.bundle)
    d = mpc_data(bundle)
    t0 = time.perf_counter()
    states = visited_states(bundle, args.duration)
    print(
        f"states: {', '.join(f'{k} {v.shape[0]}' for k, v in states.items())} "
        f"({time.perf_counter() - t0:.1f} s)",
        flush=True,
    )
    if args.max_states > 0:  # a quick look (the figures in docs/benchmarks.md use all)
        states = {k: v[: args.max_states] for k, v in states.items()}
    all_x0 = np.vstack(list(states.values()))

    # reference on every state
    qp = SparseQP(d)
    ref = ClarabelReference(qp)
    judge = ROMPC(d)
    t0 = time.perf_counter()
    ref_cost = {x0.tobytes(): judge.evaluate(x0, ref.solve(x0)).cost for x0 in all_x0}
    ref_seconds = time.perf_counter() - t0
    print(f"reference: {len(ref_cost)} Clarabel solves ({ref_seconds:.1f} s)", flush=True)

    # our step, normal priority, then FIFO
    gc.collect()
    ours = time_ours(d, states, args.repeats)
    x0_seq = [x for seq in states.values() for x in seq]
    ours_exact = exactness(judge, x0_seq, [s.u_plan for s in ours["solutions"]], ref_cost)
    ours_exact["all_ok"] = all(s.ok for s in ours["solutions"])
    ours_exact["certified"] = sum("certified" in s.status for s in ours["solutions"])
    ours_exact["active_rows_max"] = max(
        int(s.status.split(", ")[-1].split()[0]) if "active rows" in s.status else 0
        for s in ours["solutions"]
    )
    rt = None
    if args.rt_priority > 0 and set_fifo(args.rt_priority):
        try:
            rt = time_ours(d, states, args.repeats, pause=FIFO_PAUSE)
        finally:
            set_normal()
    print("our step done", flush=True)

    # cross-check of the reference with ROMPC.reference_solve (OSQP at eps 1e-10)
    cross = None
    if args.ref_stride > 0:
        sub = all_x0[:: args.ref_stride]
        diffs = []
        for x0 in sub:
            r = judge.reference_solve(x0)
            jr = ref_cost[x0.tobytes()]
            diffs.append(abs(r.cost - jr) / jr)
        cross = {"n": len(sub), "max_rel_objective_vs_reference": float(max(diffs))}

    # peers
    peers: dict[str, dict] = {}
    makers = [
        (OsqpPlain.name, lambda: OsqpPlain(qp), args.osqp_stride),
        (RompcOsqp.name, lambda: RompcOsqp(d), 1),
    ]
    if args.dompc_stride > 0:  # one instance for both scenarios (its setup takes ~1 min)
        dompc: list = []
        makers.append(
            (
                DoMpc.name,
                lambda: dompc[0] if dompc else dompc.append(DoMpc(d, bundle.dt)) or dompc[0],
                args.dompc_stride,
            )
        )
    our_median = float(np.median(ours["wall"]))
    for name, make, stride in makers:
        t0 = time.perf_counter()
        ms, plans, x0s, statuses = time_peer(make, states, stride)
        entry = _stats(ms)
        entry["statuses"] = statuses
        entry["ratio"] = entry["median"] / our_median
        entry["states_stride"] = stride
        entry["exactness"] = exactness(judge, x0s, plans, ref_cost)
        entry["seconds"] = time.perf_counter() - t0
        peers[name] = entry
        print(
            f"peer {name}: {entry['median']:.3f} ms median ({entry['seconds']:.0f} s)", flush=True
        )

    load_end = os.getloadavg()
    result = {
        "mpc_step_ms": _stats(ours["wall"]),
        "mpc_step_cpu_ms": _stats(ours["cpu"]),
        "mpc_step_ms_fifo": None if rt is None else _stats(rt["wall"]),
        "mpc_step_cpu_ms_fifo": None if rt is None else _stats(rt["cpu"]),
        "iterations": {
            "median": float(np.median(ours["iterations"])),
            "max": int(ours["iterations"].max()),
        },
        "targets": {
            "median_ms": TARGET_MEDIAN_MS,
            "max_ms": TARGET_MAX_MS,
            "violation": TARGET_VIOLATION,
            "rel_objective": TARGET_REL_OBJECTIVE,
        },
        "exactness": {
            **ours_exact,
            "reference": ClarabelReference.name,
            "reference_seconds": ref_seconds,
            "reference_cross_check": cross,
        },
        "peers": peers,
        "qp": {
            "n": d.n,
            "m": d.m,
            "N": d.N,
            "variables": d.N * d.m,
            "rows": int(judge._g.shape[0]),
            "terminal_rows": int(d.Gf.shape[0]),
        },
        "states": {k: int(v.shape[0]) for k, v in states.items()},
        "repeats": args.repeats,
        "machine": machine(),
        "load": {"start": list(load_start), "end": list(load_end)},
        "command": "python -m bench.mpc_step " + " ".join(sys.argv[1:] if argv is None else argv),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    merge_bench_json(
        args.bench_json,
        {
            "mpc_step_ms": result["mpc_step_ms"],
            "mpc_peers": {
                k: {s: v[s] for s in ("median", "p99", "max", "ratio")} for k, v in peers.items()
            },
        },
    )
    print_table(result)
    return 0


def print_table(r: dict) -> None:
    def row(name, s, ratio, ex, note=""):
        ratio_s = "1" if ratio is None else f"{ratio:.0f}x" if ratio >= 10 else f"{ratio:.1f}x"
        print(
            f"| {name} | {s['median']:.3f} | {s['p99']:.3f} | {s['max']:.3f} | {ratio_s} | "
            f"{ex['max_violation']:.1e} | {ex['max_rel_objective']:.1e} | {s['n']} {note}|"
        )

    print()
    print(
        "| step | median ms | p99 ms | max ms | vs ours | max violation | max rel. objective | solves |"
    )
    print("|---|---|---|---|---|---|---|---|")
    ex = r["exactness"]
    row("ours (DAQP), normal priority", r["mpc_step_ms"], None, ex)
    row("ours, thread CPU time", r["mpc_step_cpu_ms"], None, ex)
    if r["mpc_step_ms_fifo"]:
        row("ours, SCHED_FIFO", r["mpc_step_ms_fifo"], None, ex)
        row("ours, SCHED_FIFO, thread CPU", r["mpc_step_cpu_ms_fifo"], None, ex)
    for name, p in r["peers"].items():
        row(name, p, p["ratio"], p["exactness"])
    t = r["targets"]
    print(
        f"\ntargets: median <= {t['median_ms']} ms, max <= {t['max_ms']} ms, violation <= "
        f"{t['violation']:g}, relative objective <= {t['rel_objective']:g}"
    )
    print(f"load average start {r['load']['start']}, end {r['load']['end']}; {r['machine']['cpu']}")


if __name__ == "__main__":
    raise SystemExit(main())
