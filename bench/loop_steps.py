"""Benchmark of the run-time estimator and controller steps on the default controller bundle.

* estimator step: :meth:`ReducedOrderEstimator.step`, eq. (15) under ZOH;
* controller step: :meth:`ControlLaw.compute` (eq. 16) followed by
  :meth:`NominalROM.step` (the x_bar propagation of eq. 12), as the controller
  node and the reference simulator do every 0.01 s substep.

Each call is timed on its own (``perf_counter`` around it) over a seeded random
input sequence, so a preemption by another process shows in the p99/max and not
in the median.  Side by side in the same run: the previous implementation (field
validation with ``np.asarray``/``isfinite`` per argument, one product per matrix),
kept here as :class:`PreviousEstimator` and friends, and the bare stacked
matrix-vector product (the numpy floor).  Writes ``out/bench_loop.json`` and the
``estimator_step_us`` / ``controller_step_us`` keys of ``out/bench.json``::

    .venv/bin/python -m bench.loop_steps
    .venv/bin/python -m bench.loop_steps --bundle out/controller_bundle.npz --calls 50000

Target (issue 5, item 3): 50 us or less each.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from bench.common import merge_bench_json
from rompc_core.control_law import ControlLaw
from rompc_core.controller_bundle import load_controller_bundle
from rompc_core.estimator import ReducedOrderEstimator, is_plain
from rompc_core.nominal import NominalROM

TARGET_US = 50.0


def _old_check(name: str, x, n: int) -> np.ndarray:
    out = np.asarray(x, dtype=float)
    if out.shape != (n,):
        raise ValueError(f"{name} must be a vector of length {n}, got shape {out.shape}")
    if not math.isfinite(out.sum()):
        raise ValueError(f"{name} has non-finite entries: {out}")
    return out


class PreviousEstimator:
    """The estimator step before issue 5 (commit d205584), for the before/after table."""

    def __init__(self, est: ReducedOrderEstimator) -> None:
        self.phi, self.gamma_u, self.gamma_y = est.phi, est.gamma_u, est.gamma_y
        self.n, self.m, self.p = est.n, est.m, est.p

    def step(self, xhat, u, y):
        xhat = _old_check("estimator.xhat", xhat, self.n)
        u = _old_check("estimator.u", u, self.m)
        y = _old_check("estimator.y", y, self.p)
        return self.phi @ xhat + self.gamma_u @ u + self.gamma_y @ y


class PreviousController:
    """Control law + nominal step before issue 5 (commit d205584)."""

    def __init__(self, law: ControlLaw, nominal: NominalROM) -> None:
        self.k, self.phi, self.gamma = law.k, nominal.phi, nominal.gamma
        self.n, self.m = law.n, law.m

    def step(self, ubar, xhat, xbar):
        ubar = _old_check("control_law.ubar", ubar, self.m)
        xh = _old_check("control_law.xhat", xhat, self.n)
        xb = _old_check("control_law.xbar", xbar, self.n)
        u = ubar + self.k @ (xh - xb)
        xb = _old_check("nominal.xbar", xbar, self.n)
        ub = _old_check("nominal.ubar", ubar, self.m)
        return u, self.phi @ xb + self.gamma @ ub


def timed(f, args_seq, warmup: int = 200) -> dict:
    for a in args_seq[:warmup]:
        f(*a)
    pc = time.perf_counter
    t = np.empty(len(args_seq))
    for i, a in enumerate(args_seq):
        t0 = pc()
        f(*a)
        t[i] = pc() - t0
    t *= 1e6
    return {
        "median": float(np.median(t)),
        "p99": float(np.percentile(t, 99)),
        "max": float(np.max(t)),
        "n": int(t.size),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", default="out/controller_bundle.npz")
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--out", default="out/bench_loop.json")
    parser.add_argument("--bench-json", default="out/bench.json")
    args = parser.parse_args(argv)
    b = load_controller_bundle(args.bundle)
    est = ReducedOrderEstimator(b.rom_Ar, b.rom_Br, b.rom_Cr, b.L, dt=b.h)
    nominal = NominalROM(b.rom_Ar, b.rom_Br, dt=b.h)
    law = ControlLaw(b.K)
    n, m, p = est.n, est.m, est.p
    rng = np.random.default_rng(7)
    xs = rng.standard_normal((args.calls, n))
    xbs = rng.standard_normal((args.calls, n))
    us = rng.standard_normal((args.calls, m))
    ys = rng.standard_normal((args.calls, p))
    est_args = [(xs[i], us[i], ys[i]) for i in range(args.calls)]
    ctl_args = [(us[i], xs[i], xbs[i]) for i in range(args.calls)]

    def controller_step(ubar, xhat, xbar):
        return law.compute(ubar, xhat, xbar), nominal.step(xbar, ubar)

    old_est = PreviousEstimator(est)
    old_ctl = PreviousController(law, nominal)
    # same numbers as before, to round-off
    for a, c in zip(est_args[:50], ctl_args[:50], strict=True):
        d_est = np.max(np.abs(est.step(*a) - old_est.step(*a)))
        (u_new, xb_new), (u_old, xb_old) = controller_step(*c), old_ctl.step(*c)
        if (
            d_est > 1e-12
            or np.max(np.abs(u_new - u_old)) > 1e-12
            or np.max(np.abs(xb_new - xb_old)) > 1e-12
        ):
            raise AssertionError("optimised steps differ from the previous implementation")
    g_est = np.hstack([est.phi, est.gamma_u, est.gamma_y])
    z_est = [(np.concatenate(a),) for a in est_args]

    load0 = [round(x, 2) for x in os.getloadavg()]
    rows = {
        "estimator_step_us": timed(est.step, est_args),
        "estimator_step_us_previous": timed(old_est.step, est_args),
        "estimator_bare_product_us": timed(g_est.dot, z_est),
        "controller_step_us": timed(controller_step, ctl_args),
        "controller_step_us_previous": timed(old_ctl.step, ctl_args),
        "control_law_compute_us": timed(law.compute, ctl_args),
        "nominal_step_us": timed(lambda u, x, xb: nominal.step(xb, u), ctl_args),
    }
    # where an estimator step goes, before and after (median us of each part)
    x, u, y = est_args[0]
    z = np.concatenate((x, u, y))
    sx, su, sy = (n,), (m,), (p,)
    parts_new = {
        "3 x is_plain (type, shape, dtype)": lambda: (
            is_plain(x, sx) and is_plain(u, su) and is_plain(y, sy)
        ),
        "np.concatenate((xhat, u, y))": lambda: np.concatenate((x, u, y)),
        "finiteness: math.isfinite(z.dot(z))": lambda: math.isfinite(z.dot(z)),
        "[Phi_e Gamma_u Gamma_y].dot(z)": lambda: g_est.dot(z),
    }
    parts_old = {
        "3 x check_vector (asarray, shape, sum)": lambda: (
            _old_check("a", x, n),
            _old_check("b", u, m),
            _old_check("c", y, p),
        ),
        "Phi_e @ x + Gamma_u @ u + Gamma_y @ y": lambda: (
            est.phi @ x + est.gamma_u @ u + est.gamma_y @ y
        ),
    }
    empty = timed(lambda: None, [()] * args.calls)["median"]
    breakdown = {
        "after": {k: timed(f, [()] * args.calls)["median"] - empty for k, f in parts_new.items()},
        "before": {k: timed(f, [()] * args.calls)["median"] - empty for k, f in parts_old.items()},
        "empty_call_us": empty,
    }
    load1 = [round(x, 2) for x in os.getloadavg()]
    for when in ("before", "after"):
        for k, v in breakdown[when].items():
            print(f"  estimator part ({when}): {k:40s} {v:6.2f} us")
    print(f"default bundle: n_rom {n}, m {m}, p {p}; {args.calls} calls each")
    print("| step | median (us) | p99 (us) | max (us) |")
    print("|---|---|---|---|")
    for name, s in rows.items():
        print(f"| {name} | {s['median']:.2f} | {s['p99']:.2f} | {s['max']:.1f} |")
    print(f"load average before/after: {load0} / {load1}")
    result = {
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "numpy": np.__version__,
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        },
        "bundle": args.bundle,
        "sizes": {"n_rom": n, "m": m, "p": p},
        "load_avg_before_after": [load0, load1],
        "target_us": TARGET_US,
        **rows,
        "estimator_breakdown_us": breakdown,
        "targets_met": {
            "estimator": rows["estimator_step_us"]["median"] <= TARGET_US,
            "controller": rows["controller_step_us"]["median"] <= TARGET_US,
        },
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    keys = {
        key: {k: rows[key][k] for k in ("median", "p99", "max")}
        for key in ("estimator_step_us", "controller_step_us")
    }
    keys["estimator_peers"] = {
        "previous implementation": rows["estimator_step_us_previous"],
        "bare stacked product": rows["estimator_bare_product_us"],
    }
    keys["controller_peers"] = {"previous implementation": rows["controller_step_us_previous"]}
    merge_bench_json(args.bench_json, keys)
    print(f"wrote {out}; updated {args.bench_json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
