"""The experiment of issue 19: the unchanged controller flown on the nonlinear aircraft.

Three parts, each against the linear FOM that the guarantees are proven for:

* :func:`open_loop_convergence`: open-loop flights from small initial offsets
  ``eps * X`` (``X``: 1 deg of pitch and 1 m/s of sink rate) on the nonlinear plant and
  on the backward-Euler linear FOM (:class:`rompc_core.plant.BackwardEulerPlant`, the
  same discretisation); the largest difference of the rigid-body states shrinks like
  ``eps^2`` if the linear FOM is the nonlinear plant's linearisation, and the fitted
  log-log slope is the report's ``convergence_slope``.
* the runs (:func:`experiment_tasks`): scenarios A and B, with and without disturbances and noise
  (:data:`offline.reports.scenario_report.RUNS`, the same seeds), on the nonlinear
  plant with the bundle's controller, next to the same runs on the linear FOM: whether
  the original constraints held, the error over the bounds (every substep), and the
  largest nonlinear-minus-linear difference of each state against that row's tightening
  ``b_i - b_bar_i``.
* the sweep (:func:`sweep_summary`): scenario A from other initial offsets (undisturbed,
  so the difference is the linearisation's alone), inside the tightened position box
  and beyond scenario A's: the difference of each state fitted by ``c s^p`` in the size
  ``s = |offset| / |A's offset|`` and solved for the size at which it would use up the
  whole tightening.

Each is an independent task (:func:`run_task`, on its own plant), flown in this process
or on dask.distributed (:func:`run_tasks`: a LocalCluster, or ``--scheduler ADDRESS``).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from offline.dask_cluster import dask_client
from offline.reports.scenario_report import RUNS, fly, named
from rompc_core.bundle import BundleError
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.nonlinear_aircraft import NonlinearAircraft
from rompc_core.nonlinear_file import load_nonlinear_aircraft, plant_for
from rompc_core.nonlinear_plant import NonlinearPlant, fom_digest
from rompc_core.plant import BackwardEulerPlant
from rompc_core.scenarios import SCENARIO_A_SHIFT, scenario_a
from rompc_core.simulator import SimulationResult, metrics
from rompc_core.vehicle import N_RIGID, RIGID_STATES

log = logging.getLogger(__name__)

#: the open-loop perturbation direction: 1 deg of pitch, 1 m/s of sink (x = eps * X)
OPEN_LOOP_DIRECTION = (0.0, 0.0, float(np.radians(1.0)), 0.0, -1.0, 0.0)
OPEN_LOOP_EPS = (0.125, 0.25, 0.5, 1.0)
OPEN_LOOP_SECONDS = 1.0
#: the sweep's initial offsets (dp_x, dp_z) in m: half of A's, A's, 1.3 x A's (dp_z near
#: its tightened bound, 6.85 m on the default bundle), then further behind, to 4 x A's dp_x
SWEEP_OFFSETS: tuple[tuple[float, float], ...] = (
    (5.0, -2.5), (10.0, -5.0), (13.0, -6.5), (20.0, -5.0), (40.0, -5.0),
)  # fmt: skip


def _percentiles(seconds: list[float]) -> dict[str, float]:
    ms = 1e3 * np.asarray(seconds, dtype=float)
    return {
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(ms.max()),
    }


def fit_power(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """``(c, p)`` of the least-squares fit ``log y = log c + p log x``."""
    p, logc = np.polyfit(np.log(x), np.log(y), 1)
    return float(np.exp(logc)), float(p)


def open_loop_convergence(
    plant: NonlinearPlant,
    eps: tuple[float, ...] = OPEN_LOOP_EPS,
    seconds: float = OPEN_LOOP_SECONDS,
) -> dict[str, Any]:
    """Nonlinear minus linear open-loop flights from ``eps * X`` (module docstring):
    ``differences`` (max over time and the six rigid-body states, relative to ``eps``'s
    largest state excursion) and the fitted ``slope`` of the absolute differences."""
    linear = BackwardEulerPlant(plant.sys, dt=plant.dt)
    direction = np.zeros(plant.n)
    direction[:N_RIGID] = OPEN_LOOP_DIRECTION
    steps = round(seconds / plant.dt)
    u = np.zeros(2)
    diffs, sizes = [], []
    for e in eps:
        plant.reset(e * direction)
        linear.reset(e * direction)
        worst, size = 0.0, 0.0
        for _ in range(steps):
            plant.advance(u)
            linear.advance(u)
            yl = linear.measure()
            worst = max(worst, float(np.max(np.abs(plant.measure() - yl))))
            size = max(size, float(np.max(np.abs(yl))))
        diffs.append(worst)
        sizes.append(size)
    c, p = fit_power(np.asarray(eps), np.asarray(diffs))
    return {
        "eps": list(eps),
        "direction": list(OPEN_LOOP_DIRECTION),
        "seconds": seconds,
        "max_abs_difference": diffs,
        "max_abs_linear": sizes,
        "slope": p,
        "coefficient": c,
    }


def _difference(nl: SimulationResult, lin: SimulationResult) -> np.ndarray:
    """Largest |nonlinear - linear| of each rigid-body state over the MPC phase."""
    k0 = nl.mpc_start
    return np.max(np.abs(nl.xi[k0:] - lin.xi[k0:]), axis=0)


def tightening_margins(b: ControllerBundle) -> np.ndarray:
    """``b_i - b_bar_i`` of the six rigid-body constraints (SI)."""
    return np.asarray(b.z_box, dtype=float) - np.asarray(b.z_tight, dtype=float)


def compare_run(
    b: ControllerBundle,
    plant: NonlinearPlant,
    scenario: Any,
    draws: str,
    duration: float,
    seed: int,
) -> tuple[dict[str, Any], SimulationResult, SimulationResult]:
    """One run on the nonlinear plant and on the linear FOM (same draws): the entry of
    the report and the two results."""
    constraints = named(np.concatenate([b.z_box, b.u_box]))
    bounds = named(b.error_bound)
    t0 = time.perf_counter()
    nl = fly(b, scenario, draws, duration, seed, plant=plant)
    wall = time.perf_counter() - t0
    lin = fly(b, scenario, draws, duration, seed)
    m = metrics(nl, constraints=constraints, bounds=bounds, bounds_at="all")
    m_lin = metrics(lin, constraints=constraints, bounds=bounds, bounds_at="all")
    diff = _difference(nl, lin)
    margin = tightening_margins(b)
    entry = {
        "converged": m["converged"],
        "violated": m["violated"],
        "max_abs_error_over_bound": m["max_abs_error_over_bound"],
        "max_abs_error_over_bound_linear": m_lin["max_abs_error_over_bound"],
        "min_margin": m["min_margin"],
        "linearisation_difference": dict(zip(RIGID_STATES, map(float, diff), strict=True)),
        "linearisation_over_tightening": dict(
            zip(RIGID_STATES, map(float, diff / margin), strict=True)
        ),
        "plant_step_ms": _percentiles(plant.step_seconds),
        "newton_iterations": {
            "mean": float(np.mean(plant.iterations)),
            "max": int(np.max(plant.iterations)),
        },
        "jacobian_refreshes": plant.refreshes,
        "wall_seconds": wall,
    }
    return entry, nl, lin


#: the open-loop check's Newton tolerance: far below the differences it measures
CONVERGENCE_TOL = 1e-11


def sweep_name(offset: tuple[float, float]) -> str:
    """The task name of a sweep offset (scenario A's own is the run ``"A"``)."""
    if tuple(offset) == tuple(SCENARIO_A_SHIFT):
        return "A"
    return f"sweep_{offset[0]:g}_{offset[1]:g}"


def experiment_tasks(
    duration: float,
    seed: int,
    offsets: tuple[tuple[float, float], ...] = SWEEP_OFFSETS,
    runs: tuple[str, ...] = tuple(key for key, _ in RUNS),
) -> list[dict[str, Any]]:
    """The experiment as independent tasks: the open-loop check, the runs of the scenario
    report named in ``runs`` (same seeds) and the sweep's offsets other than scenario
    A's own."""
    tasks: list[dict[str, Any]] = [{"kind": "open_loop", "name": "open_loop"}]
    for idx, (key, disturbed) in enumerate(RUNS):
        if key not in runs:
            continue
        tasks.append(
            {
                "kind": "run", "name": key, "scenario": key[0], "offset": None,
                "draws": "uniform" if disturbed else "off", "seed": seed + idx,
                "duration": duration,
            }
        )  # fmt: skip
    for dp in offsets:
        if tuple(dp) != tuple(SCENARIO_A_SHIFT):
            tasks.append(
                {
                    "kind": "run", "name": sweep_name(dp), "scenario": "A",
                    "offset": [float(dp[0]), float(dp[1])], "draws": "off", "seed": 0,
                    "duration": duration,
                }
            )  # fmt: skip
    return tasks


def run_task(
    b: ControllerBundle, aircraft: NonlinearAircraft, digest: str, task: dict[str, Any]
) -> dict[str, Any]:
    """One task of :func:`experiment_tasks` on a fresh plant: ``{"name", "entry"}`` and, for
    the runs, the time axis and both rigid-body trajectories (for the figures)."""
    if task["kind"] == "open_loop":
        plant = plant_for(aircraft, digest, b.fom(), b.h, tol=CONVERGENCE_TOL)
        return {"name": task["name"], "entry": open_loop_convergence(plant)}
    plant = plant_for(aircraft, digest, b.fom(), b.h)
    if task["offset"] is None:
        scenario: Any = task["scenario"]
    else:
        n_rom, n_fom = np.asarray(b.rom_Ar).shape[0], b.fom_A.shape[0]
        scenario = scenario_a(n_rom, n_fom, *task["offset"])
    try:
        entry, nl, lin = compare_run(
            b, plant, scenario, task["draws"], task["duration"], task["seed"]
        )
    except RuntimeError as exc:  # e.g. the first QP infeasible: outside the MPC's reach
        return {"name": task["name"], "entry": {"failed": str(exc)}}
    entry["iterations"] = list(plant.iterations)
    entry["step_seconds"] = list(plant.step_seconds)
    return {"name": task["name"], "entry": entry, "t": nl.t, "xi": nl.xi, "xi_linear": lin.xi}


def run_tasks(
    b: ControllerBundle,
    aircraft_path: str | Path,
    tasks: list[dict[str, Any]],
    workers: int = 2,
    scheduler: str | None = None,
) -> dict[str, dict[str, Any]]:
    """Every task, by name: in this process for ``workers = 0``, else on dask
    (:mod:`offline.dask_cluster`; the bundle and the aircraft are sent to the workers, so
    a cluster needs no shared file system)."""
    aircraft, digest = load_nonlinear_aircraft(aircraft_path)
    if fom_digest(b.fom()) != digest:  # one model, checked here before any task (no LU)
        raise BundleError(
            f"{aircraft_path}: made for another linear FOM (digest {digest}); rebuild both "
            "with python -m offline.cli run"
        )
    if workers == 0 and scheduler is None:
        return {t["name"]: run_task(b, aircraft, digest, t) for t in tasks}
    from distributed import as_completed

    out = {}
    with dask_client(workers, scheduler) as (client, _):
        b_future = client.scatter(b, broadcast=True, hash=False)
        a_future = client.scatter(aircraft, broadcast=True, hash=False)
        futures = [
            client.submit(run_task, b_future, a_future, digest, t, key=f"nonlinear-{t['name']}")
            for t in tasks
        ]
        try:
            for fut in as_completed(futures):
                result = fut.result()
                out[result["name"]] = result
                log.info("nonlinear: %s done", result["name"])
        finally:
            for fut in futures:
                fut.cancel()
    return out


def sweep_summary(
    b: ControllerBundle, entries: dict[tuple[float, float], dict[str, Any]]
) -> dict[str, Any]:
    """The sweep's rows by offset, and the size at which the fitted difference ``c s^p``
    of each state would reach its tightening (module docstring)."""
    margin = tightening_margins(b)
    unit = float(np.hypot(*SCENARIO_A_SHIFT))
    rows, diffs = [], []
    for (dp_x, dp_z), entry in sorted(entries.items(), key=lambda kv: np.hypot(*kv[0])):
        size = float(np.hypot(dp_x, dp_z)) / unit
        row: dict[str, Any] = {"dp_x": dp_x, "dp_z": dp_z, "size": size}
        if "failed" in entry:
            rows.append({**row, "failed": entry["failed"]})
            continue
        d = np.array([entry["linearisation_difference"][k] for k in RIGID_STATES])
        diffs.append((size, d))
        rows.append(
            {
                **row,
                "converged": entry["converged"],
                "violated": entry["violated"],
                "linearisation_difference": entry["linearisation_difference"],
                "worst_over_tightening": float(np.max(d / margin)),
                "worst_state": RIGID_STATES[int(np.argmax(d / margin))],
            }
        )
    result: dict[str, Any] = {"unit_offset_m": list(SCENARIO_A_SHIFT), "runs": rows}
    if len(diffs) >= 2:
        s_arr = np.array([s for s, _ in diffs])
        d_arr = np.array([d for _, d in diffs])
        exhaust, slopes = {}, {}
        for i, name in enumerate(RIGID_STATES):
            if np.all(d_arr[:, i] > 0.0):
                c, p = fit_power(s_arr, d_arr[:, i])
                slopes[name] = p
                exhaust[name] = float((margin[i] / c) ** (1.0 / p)) if p > 0 else float("inf")
        worst = min(exhaust, key=exhaust.get)
        result.update(
            slope_per_state=slopes,
            exhausting_size_per_state=exhaust,
            exhausting_state=worst,
            exhausting_size=exhaust[worst],
            exhausting_offset_m=exhaust[worst] * unit,
        )
    return result
