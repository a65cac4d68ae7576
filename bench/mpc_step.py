"""Benchmark of the MPC step (issue 5 item 1, issue 13 item 7): one QP of eq. (14) per
nominal state that scenarios A and B visit, in closed-loop order, our step against peers
configured as their own experts would, in the same run.

    .venv/bin/python -m bench.mpc_step                  # default bundle, ~5 min on 2 cores
    .venv/bin/python -m bench.mpc_step --peers all      # + OSQP sparse: ~15 min
    .venv/bin/python -m bench.mpc_step --peers osqp-condensed piqp-dense --max-states 100
    .venv/bin/python -m bench.mpc_step --stride do-mpc=10 --tol osqp-condensed=1e-10

Steps (default controller bundle ``out/controller_bundle.npz``: 26-state ROM, N = 20,
m = 2, 40 variables, 2,402 inequality rows: 228 state, 80 input, 1,134 terminal set and
960 between samples):

1. the reference simulator flies scenarios A and B (40 s after t = 0, no disturbance or
   noise) and records the nominal state x_bar at every QP (800 + 800 states);
2. the **reference** on every state: Clarabel's interior-point method, tolerances 1e-10,
   on the sparse formulation (states as variables) built here from the data, not from
   ``ROMPC``'s matrices; ``ROMPC.reference_solve`` (OSQP at eps 1e-10, ~0.2-0.4 s a
   state) cross-checks it on every ``--ref-stride``-th state;
3. **our step** (``ROMPC(...).solve``, DAQP) runs once over both sequences untimed
   (warm-up), then ``--repeats`` times timed, a fresh planner per scenario and pass, so the
   warm starts are the closed loop's; once at normal priority and, when the process may
   (root or CAP_SYS_NICE), once at SCHED_FIFO priority (``--rt-priority``), the way a
   control node is deployed (with a 0.2 ms pause between solves, untimed, so the kernel's
   real-time throttling does not stop the process).  Wall time per call
   (``perf_counter``) and the thread's CPU time (``thread_time``);
4. the **peers**, each on the same QP from the same states in the same order (the table
   in :data:`PEERS`).  Each is set up the way its own documentation advises for a
   parametric QP solved over and over: the problem built once and only the x0-dependent
   vectors updated, a warm start where the solver has one (from the previous state's
   solution, shifted by one stage where the solver takes a primal-dual guess), tolerances
   tight enough to reach our accuracy and iteration limits that do not bind.  Their
   figures are **time to accuracy**: every peer with a tolerance is first run over the
   calibration states (the first ``--cal-states`` QPs of each scenario, where the MPC
   takes over and the rows bind) at each tolerance of its ladder, loosest first; the
   loosest at which every calibration plan reaches :data:`ACC_VIOLATION` and
   :data:`ACC_REL_OBJECTIVE` (against the reference) is the one timed.  The timed pass
   then reports, state by state, the plans that did not reach it.  A peer with a warm
   start solves the state before each timed one first (untimed), so it is timed warm as
   in the closed loop; the first state of each scenario it solves cold, as our step does.

Accuracy (:data:`ACC_VIOLATION`, :data:`ACC_REL_OBJECTIVE`): our plans carry a
duality-gap certificate of 1e-9 J and hold the rows to DAQP's 1e-10; measured against the
reference they reach a violation of 1e-16 and an objective within 5e-11 (the reference's
own resolution: on the states with active rows every solver that converged lands 1e-11
to 6e-11 from it).  A peer "reached our accuracy" on a state when its plan violates no row
by more than 1e-9 and its objective is within 1e-9 (relative) of the reference's.  The
project's looser targets (:data:`TARGET_VIOLATION`, :data:`TARGET_REL_OBJECTIVE`) are
reported as well.  Plans are judged by :meth:`ROMPC.evaluate` (re-simulated from the
inputs, independent of every solver's matrices).

Prints a table, writes ``out/bench_mpc.json`` and the ``mpc_step_ms`` / ``mpc_peers`` keys of
``out/bench.json`` (DESIGN section 8).  A peer whose package cannot be imported is left out
and named in the JSON (``peers_skipped``).
"""

from __future__ import annotations

import os

# single-threaded BLAS for the small dense products (measured: threads only add overhead
# at these sizes; set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import contextlib
import ctypes
import gc
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.common import machine as common_machine
from bench.common import merge_bench_json
from bench.qp_forms import ClarabelReference, CondensedQP, SparseQP
from bench.qp_peers import DEFAULT_PEERS, PEERS, DoMpc, Peer
from rompc_core.assembly import mpc_data
from rompc_core.controller_bundle import load_controller_bundle
from rompc_core.mpc import ROMPC, MPCData

TARGET_MEDIAN_MS = 0.2
TARGET_MAX_MS = 1.0
TARGET_VIOLATION = 1e-7
TARGET_REL_OBJECTIVE = 1e-6
# "our accuracy" (module docstring): what a peer's plan must reach on a state
ACC_VIOLATION = 1e-9
ACC_REL_OBJECTIVE = 1e-9
SCENARIOS = ("A", "B")
FIFO_PAUSE = 2e-4  # s between solves in the SCHED_FIFO run (the node runs at 20 Hz)
CAL_STATES = 12  # calibration: the first QPs of each scenario (B's first 7 have active rows)
MISSES_KEPT = 20  # states that missed the accuracy, listed per peer in the JSON


# ------------------------------------------------------------------ the states
def visited_states(bundle, duration: float) -> dict[str, np.ndarray]:
    """Nominal states x_bar at every QP of scenarios A and B (reference simulator)."""
    from offline.reports.scenario_report import fly

    out = {}
    for name in SCENARIOS:
        res = fly(bundle, name, "off", duration, 0)
        out[name] = np.array([plan[0] for plan in res.x_plan])
    return out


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


def _solve(peer: Peer, x0: np.ndarray) -> tuple[np.ndarray, float, str]:
    """``(plan, ms, status)`` of one timed solve (an exception is a failed solve)."""
    before = dict(peer.statuses)
    t0 = time.perf_counter()
    try:
        u = peer.solve(x0)
    except Exception as exc:  # noqa: BLE001 - a peer's failure is a result, not a crash
        ms = (time.perf_counter() - t0) * 1e3
        peer._count(f"error: {type(exc).__name__}")
        return np.full((peer.d.N, peer.d.m), np.nan), ms, f"error: {exc}"
    ms = (time.perf_counter() - t0) * 1e3
    new = [k for k, v in peer.statuses.items() if v != before.get(k, 0)]
    return u, ms, new[0] if new else ""


def run_peer(peer: Peer, states: dict, indices: dict[str, list[int]]) -> list[dict]:
    """Timed solves of ``peer`` at ``indices`` (per scenario, ascending), in closed-loop
    order: the first state of a scenario cold (``reset``), a warm-starting peer first
    solving the state before each timed one (untimed) unless it was the last solved.  One
    untimed solve before all (first-call costs)."""
    first = next(iter(states.values()))
    _solve(peer, first[min(1, len(first) - 1)])
    records = []
    for name, seq in states.items():
        peer.reset()
        last = None
        for k in indices[name]:
            if peer.warm and k > 0 and last != k - 1:
                _solve(peer, seq[k - 1])
            u, ms, status = _solve(peer, seq[k])
            last = k
            records.append({"scenario": name, "index": k, "x0": seq[k], "u": u, "ms": ms})
            records[-1]["status"] = status
    return records


def judge_records(judge: ROMPC, records: list[dict], ref_cost: dict) -> None:
    """Add each plan's ``violation`` and ``rel_objective`` (against the reference)."""
    for r in records:
        ev = judge.evaluate(r["x0"], r["u"])
        if not np.isfinite(ev.cost):
            r["violation"] = r["rel_objective"] = float("inf")
            continue
        jr = ref_cost[r["x0"].tobytes()]
        r["violation"] = float(ev.max_violation)
        r["rel_objective"] = float(abs(ev.cost - jr) / max(jr, 1e-300))


def _reached(r: dict, viol: float = ACC_VIOLATION, rel: float = ACC_REL_OBJECTIVE) -> bool:
    return r["violation"] <= viol and r["rel_objective"] <= rel


def exactness(records: list[dict]) -> dict:
    """Max violation and relative objective error of the plans with a finite cost, how
    many plans reached our accuracy and the project's targets, and the first misses."""
    finite = [r for r in records if np.isfinite(r["violation"])]
    misses = [r for r in records if not _reached(r)]
    return {
        "max_violation": max((r["violation"] for r in finite), default=float("nan")),
        "max_rel_objective": max((r["rel_objective"] for r in finite), default=float("nan")),
        "failed": len(records) - len(finite),
        "n": len(records),
        "reached": len(records) - len(misses),
        "reached_targets": sum(
            _reached(r, TARGET_VIOLATION, TARGET_REL_OBJECTIVE) for r in records
        ),
        "misses": [
            {
                "scenario": r["scenario"],
                "index": r["index"],
                "violation": r["violation"],
                "rel_objective": r["rel_objective"],
                "ms": r["ms"],
                "status": r.get("status", ""),
            }
            for r in misses[:MISSES_KEPT]
        ],
    }


def calibrate(make: Callable, ladder, states: dict, n_cal: int, judge, ref_cost) -> tuple:
    """``(tolerance, peer, record)``: ``make(tol)`` over the first ``n_cal`` states of each
    scenario at each tolerance of ``ladder``, loosest first, until every plan reaches our
    accuracy; the tightest when none does.  ``(None,)``: nothing to calibrate."""
    if tuple(ladder) == (None,):
        return None, make(None), []
    cal = {k: list(range(min(n_cal, len(v)))) for k, v in states.items()}
    record = []
    for tol in ladder:
        t0 = time.perf_counter()
        peer = make(tol)
        recs = run_peer(peer, states, cal)
        judge_records(judge, recs, ref_cost)
        ms = np.array([r["ms"] for r in recs])
        ok = sum(_reached(r) for r in recs)
        record.append(
            {
                "tol": tol,
                "reached": ok,
                "n": len(recs),
                "median_ms": float(np.median(ms)),
                "max_ms": float(ms.max()),
                "seconds": time.perf_counter() - t0,
            }
        )
        if ok == len(recs):
            break
    return tol, peer, record


@contextlib.contextmanager
def quiet_stdout():
    """File descriptor 1 to /dev/null: OSQP 1.1 prints an unconditional line whenever
    polishing finds no active row (osqp/osqp#785), CasADi's plugins print on creation."""
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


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
    return common_machine(
        ("numpy", "scipy", "daqp", "osqp", "clarabel", "piqp", "do-mpc", "casadi")
    )


def _key_values(pairs: list[str], kind: Callable, option: str) -> dict:
    out = {}
    for item in pairs or []:
        key, sep, value = item.partition("=")
        if not sep or key not in PEERS:
            raise SystemExit(f"{option} {item!r}: expected PEER=VALUE with PEER in {list(PEERS)}")
        out[key] = kind(value)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", default="out/controller_bundle.npz")
    parser.add_argument("--duration", type=float, default=40.0, help="s after t = 0")
    parser.add_argument("--repeats", type=int, default=3, help="timed passes of our step")
    parser.add_argument(
        "--peers", nargs="*", default=DEFAULT_PEERS, choices=[*PEERS, "all"], help="or all"
    )
    parser.add_argument(
        "--stride", action="append", metavar="PEER=K", help="time every K-th state (repeatable)"
    )
    parser.add_argument(
        "--tol", action="append", metavar="PEER=T", help="fix the tolerance (no calibration)"
    )
    parser.add_argument("--cal-states", type=int, default=CAL_STATES, help="per scenario")
    parser.add_argument("--ref-stride", type=int, default=40, help="0: skip reference_solve")
    parser.add_argument("--rt-priority", type=int, default=10, help="0: skip the FIFO run")
    parser.add_argument("--max-states", type=int, default=0, help="per scenario (0: all)")
    parser.add_argument("--out", default="out/bench_mpc.json")
    parser.add_argument("--bench-json", default="out/bench.json")
    args = parser.parse_args(argv)
    if "all" in args.peers:
        args.peers = list(PEERS)
    strides = _key_values(args.stride, int, "--stride")
    fixed_tol = _key_values(args.tol, float, "--tol")
    load_start = os.getloadavg()
    t_start = time.perf_counter()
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
    cqp = CondensedQP(qp)
    ref = ClarabelReference(qp)
    judge = ROMPC(d)
    t0 = time.perf_counter()
    ref_cost = {x0.tobytes(): judge.evaluate(x0, ref.solve(x0)).cost for x0 in all_x0}
    ref_seconds = time.perf_counter() - t0
    print(f"reference: {len(ref_cost)} Clarabel solves ({ref_seconds:.1f} s)", flush=True)

    # our step, normal priority, then FIFO
    gc.collect()
    ours = time_ours(d, states, args.repeats)
    ours_records = [
        {"scenario": name, "index": k, "x0": x, "u": sol.u_plan, "ms": float("nan")}
        for (name, k, x), sol in zip(
            [(name, k, x) for name, seq in states.items() for k, x in enumerate(seq)],
            ours["solutions"],
            strict=True,
        )
    ]
    judge_records(judge, ours_records, ref_cost)
    ours_exact = exactness(ours_records)
    ours_exact["all_ok"] = all(s.ok for s in ours["solutions"])
    ours_exact["certified"] = sum("certified" in s.status for s in ours["solutions"])
    active = [
        int(s.status.split(", ")[-1].split()[0]) if "active rows" in s.status else 0
        for s in ours["solutions"]
    ]
    ours_exact["active_rows_max"] = max(active)
    ours_exact["states_with_active_rows"] = sum(a > 0 for a in active)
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
    import importlib
    import warnings
    from types import SimpleNamespace

    ctx = SimpleNamespace(qp=qp, cqp=cqp, d=d, dt=bundle.dt)
    peers: dict[str, dict] = {}
    skipped: dict[str, str] = {}
    our_median = float(np.median(ours["wall"]))
    for key in args.peers:
        factory, cls, stride, module = PEERS[key]
        try:
            with warnings.catch_warnings():  # do-mpc announces its optional features
                warnings.simplefilter("ignore")
                importlib.import_module(module)
        except ImportError as exc:
            skipped[key] = f"{module}: {exc}"
            print(f"peer {key}: skipped ({skipped[key]})", flush=True)
            continue
        stride = strides.get(key, stride)
        t0 = time.perf_counter()
        with quiet_stdout():
            if key in fixed_tol:
                tol, ladder = fixed_tol[key], []
                peer = factory(ctx, tol)
            else:
                tol, peer, ladder = calibrate(
                    lambda t, f=factory: f(ctx, t), cls.ladder, states, args.cal_states,
                    judge, ref_cost,
                )  # fmt: skip
            peer.statuses.clear()
            records = run_peer(peer, states, {k: list(range(0, len(v), stride)) for k, v in states.items()})  # fmt: skip
        judge_records(judge, records, ref_cost)
        ms = np.array([r["ms"] for r in records])
        entry = {
            "key": key,
            "name": peer.name,
            "formulation": peer.formulation,
            "warm_start": peer.warm_start,
            "tolerance": {"setting": cls.tol_name, "value": tol},
            "ladder": ladder,
            **_stats(ms),
            "ratio": float(np.median(ms)) / our_median,
            "states_stride": stride,
            "statuses": _counts(r["status"] for r in records),  # the timed solves
            "exactness": exactness(records),
            "seconds": time.perf_counter() - t0,
        }
        if isinstance(peer, DoMpc):
            entry["nlp_rows"] = peer.rows
        peers[key] = entry
        ex = entry["exactness"]
        print(
            f"peer {key}: {entry['median']:.3f} ms median, tol {tol}, reached "
            f"{ex['reached']}/{ex['n']} ({entry['seconds']:.0f} s)",
            flush=True,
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
        "accuracy": {
            "violation": ACC_VIOLATION,
            "rel_objective": ACC_REL_OBJECTIVE,
            "calibration_states_per_scenario": args.cal_states,
        },
        "exactness": {
            **ours_exact,
            "reference": ClarabelReference.name,
            "reference_seconds": ref_seconds,
            "reference_cross_check": cross,
        },
        "peers": peers,
        "peers_skipped": skipped,
        "qp": {
            "n": d.n,
            "m": d.m,
            "N": d.N,
            "variables": d.N * d.m,
            "rows": int(judge.qp.g.shape[0]),
            "terminal_rows": int(d.Gf.shape[0]),
        },
        "states": {k: int(v.shape[0]) for k, v in states.items()},
        "repeats": args.repeats,
        "seconds": time.perf_counter() - t_start,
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
                p["name"]: {
                    **{s: p[s] for s in ("median", "p99", "max", "ratio", "n")},
                    "reached": p["exactness"]["reached"],
                }
                for p in peers.values()
            },
        },
    )
    print_table(result)
    return 0


def _counts(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for item in items:
        out[item] = out.get(item, 0) + 1
    return out


def _ratio(ratio: float | None) -> str:
    if ratio is None:
        return "1"
    return f"{ratio:,.0f}x" if ratio >= 10 else f"{ratio:.1f}x"


def print_table(r: dict) -> None:
    ex = r["exactness"]
    print()
    print(
        "| step | median ms | p99 ms | max ms | vs ours | max violation | max rel. objective | solves |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, key in (
        ("ours (DAQP), normal priority", "mpc_step_ms"),
        ("ours, thread CPU time", "mpc_step_cpu_ms"),
        ("ours, SCHED_FIFO", "mpc_step_ms_fifo"),
        ("ours, SCHED_FIFO, thread CPU", "mpc_step_cpu_ms_fifo"),
    ):
        s = r[key]
        if s:
            print(
                f"| {name} | {s['median']:.3f} | {s['p99']:.3f} | {s['max']:.3f} | 1 | "
                f"{ex['max_violation']:.1e} | {ex['max_rel_objective']:.1e} | {s['n']} |"
            )
    acc = r["accuracy"]
    print(
        f"\npeers (time to accuracy: violation <= {acc['violation']:g}, relative objective <= "
        f"{acc['rel_objective']:g}):\n"
    )
    print(
        "| peer | formulation | warm start | tolerance | median ms | p99 ms | max ms | vs ours "
        "| reached | max violation | max rel. objective | states |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for p in r["peers"].values():
        e, tol = p["exactness"], p["tolerance"]
        tol_s = "fixed" if tol["value"] is None else f"{tol['setting']} {tol['value']:g}"
        print(
            f"| {p['name']} | {p['formulation']} | {p['warm_start']} | {tol_s} | "
            f"{p['median']:.3f} | {p['p99']:.3f} | {p['max']:.3f} | {_ratio(p['ratio'])} | "
            f"{e['reached']}/{e['n']} | {e['max_violation']:.1e} | {e['max_rel_objective']:.1e} "
            f"| every {p['states_stride']} |"
        )
    print("\ncalibration (tolerance: plans that reached our accuracy / calibration states):")
    for key, p in r["peers"].items():
        steps = ", ".join(f"{c['tol']:g}: {c['reached']}/{c['n']}" for c in p["ladder"])
        print(f"  {key}: {steps or 'none (fixed)'}")
    for key, why in r["peers_skipped"].items():
        print(f"skipped {key}: {why}")
    t = r["targets"]
    print(
        f"\ntargets: median <= {t['median_ms']} ms, max <= {t['max_ms']} ms, violation <= "
        f"{t['violation']:g}, relative objective <= {t['rel_objective']:g}"
    )
    print(f"load average start {r['load']['start']}, end {r['load']['end']}; {r['machine']['cpu']}")
    print(f"run: {r['seconds']:.0f} s")


if __name__ == "__main__":
    raise SystemExit(main())
