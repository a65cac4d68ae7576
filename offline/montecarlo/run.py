"""One Monte Carlo run: fly ``(scenario, index)`` and keep a small result record.

The record holds only what the campaign checks (paper IV.E guarantees, DESIGN.md §5):

* ``violations``: the original constraints whose margin is negative (true rigid-body
  state and applied command, MPC phase ``t >= 0``);
* ``min_margin``: per constraint, ``bound - max |value|`` (SI);
* ``max_abs_error_over_bound``: per tightening row, ``max |H^f e| / Delta_i`` (states:
  ``e`` the rigid-body part of ``x^f - V x_bar``) or ``max |K d| / Delta_i`` (inputs:
  ``d = x_hat - x_bar``) over every 0.01 s substep, where the default bounds hold;
  ``..._at_samples`` the same at the MPC sample times only, for information;
* ``converged``, ``planner_failures`` and the largest violation of the tightened sets
  by a nominal plan (<= 0: every plan inside them);
* ``waved_off``: the run abandoned the approach (``rompc_core.waveoff``: the first
  QP was infeasible, say), with ``waveoff_time``, ``waveoff_reason`` and
  ``waveoff_climb_m``; its ``violations`` and margins hold the go-around to its own
  constraints from the wave-off on (``simulator.metrics``), and the campaign counts the
  wave-off itself as a failed approach.

The fields under ``result`` depend on the spec and the key only (bit for bit, as
JSON floats round-trip); ``wall_seconds`` is kept beside them.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from offline.montecarlo.spec import BOUNDS_AT, SCHEMA, code_digest, draw_mode, run_seed
from offline.reports.scenario_report import fly, named, plan_violation
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.simulator import metrics


def run_one(
    b: ControllerBundle,
    scenario: str,
    index: int,
    *,
    base_seed: int,
    vertex_fraction: float,
    duration: float,
    spec_hash: str,
) -> dict[str, Any]:
    """Fly run ``(scenario, index)`` on bundle ``b``; the record of the module docstring.

    Fresh loop objects every run (:func:`offline.reports.scenario_report.fly`), so no
    warm start or plant state passes from one run to the next.  A run whose simulation
    raises gets ``error`` (the message) instead of the checks; it counts as failed.
    """
    seed = run_seed(base_seed, scenario, index)
    mode = draw_mode(index, vertex_fraction)
    record: dict[str, Any] = {
        "schema": SCHEMA,
        "spec_hash": spec_hash,
        "code_digest": code_digest(),
        "scenario": scenario,
        "index": int(index),
    }
    result: dict[str, Any] = {"seed": seed, "draws": mode}
    t0 = time.perf_counter()
    # one BLAS thread, as in a dask worker: a multi-threaded BLAS may sum in another
    # order and change the last bits of the record
    with threadpool_limits(limits=1):
        result |= _fly_and_check(b, scenario, mode, duration, seed)
    record["result"] = result
    record["wall_seconds"] = time.perf_counter() - t0
    return record


def _fly_and_check(
    b: ControllerBundle, scenario: str, mode: str, duration: float, seed: int
) -> dict[str, Any]:
    try:
        res = fly(b, scenario, mode, duration, seed, waveoff=True)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    constraints = named(np.concatenate([b.z_box, b.u_box]))
    bounds = named(b.error_bound)
    m = metrics(res, constraints=constraints, bounds=bounds, bounds_at=BOUNDS_AT)
    m_samples = metrics(res, constraints=constraints, bounds=bounds, bounds_at="samples")
    margin = {k: v for k, v in m["min_margin"].items() if not k.endswith("_deg")}
    return {
        "converged": m["converged"],
        "violations": [k for k, v in margin.items() if v < 0.0],
        "min_margin": margin,
        "max_abs_error_over_bound": m["max_abs_error_over_bound"],
        "max_abs_error_over_bound_at_samples": m_samples["max_abs_error_over_bound"],
        "planner_failures": m["planner_failures"],
        "nominal_plan_max_violation_of_tightened": plan_violation(res, b),
        "n_steps": res.n_steps,
        "waved_off": m["waved_off"],
        **(
            {
                "waveoff_time": m["waveoff_time"],
                "waveoff_reason": res.meta["waveoff_reason"],
                "waveoff_climb_m": m["waveoff_climb_m"],
            }
            if m["waved_off"]
            else {}
        ),
    }
