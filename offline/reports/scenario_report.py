"""The ``scenarios`` section: scenarios A and B (paper V.C), each with and without
disturbances and noise, flown by the reference simulator on the bundle's numbers."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from offline.reports.scenario_plots import plot_scenario
from offline.synthesis.handover import handover_certificate
from rompc_core.assembly import loop_parts, scenario_from_bundle
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.scenarios import Scenario
from rompc_core.simulator import (
    CONVERGENCE_BALL,
    PlanFailed,
    SimulationResult,
    metrics,
    simulate,
)
from rompc_core.vehicle import INPUTS, RIGID_STATES
from rompc_core.waveoff import DEFAULT_CLIMB_RATE, DEFAULT_MAX_FALLBACKS, WAVEOFF, WaveOff

log = logging.getLogger(__name__)

NAMES = RIGID_STATES + INPUTS
RUNS = (("A", False), ("A_disturbed", True), ("B", False), ("B_disturbed", True))


def named(values: np.ndarray) -> dict[str, float]:
    return {name: float(v) for name, v in zip(NAMES, values, strict=True)}


def plan_violation(result: SimulationResult, b: ControllerBundle) -> float:
    """Largest violation of the tightened sets by any nominal ROM plan (states i >= 1,
    inputs i >= 0); <= 0 means every plan satisfied them. The climb-out trajectories of a
    wave-off leave the approach on purpose and are not counted."""
    mode = result.plan_mode if result.plan_mode.size else np.zeros(result.plan_k.size, int)
    keep = mode != WAVEOFF
    if not np.any(keep):
        return float("-inf")
    z = np.abs(result.x_plan[keep, 1:, : len(RIGID_STATES)]) - b.z_tight
    u = np.abs(result.u_plan[keep]) - b.u_tight
    return float(max(z.max(), u.max()))


def settling_time(result: SimulationResult, ball: np.ndarray = CONVERGENCE_BALL) -> float | None:
    """Seconds after the MPC takes over (t = 0) from which every rigid-body state stays
    inside ``ball`` (the "converged" ball of :func:`rompc_core.simulator.metrics`) to the
    end of the run; None when the last sample is outside."""
    k0 = result.mpc_start
    outside = np.any(np.abs(result.xi[k0:]) > np.asarray(ball), axis=1)
    if outside[-1]:
        return None
    last = np.flatnonzero(outside)
    k = k0 if last.size == 0 else k0 + int(last[-1]) + 1
    return float(result.t[k] - result.t[k0])


def fly(
    b: ControllerBundle,
    scenario: str | Scenario,
    draws: str,
    duration: float,
    seed: int,
    wrap_planner: Callable[[Any], Any] | None = None,
    waveoff: bool = False,
    climb_rate: float = DEFAULT_CLIMB_RATE,
    max_fallbacks: int = DEFAULT_MAX_FALLBACKS,
    plant: Any = None,
) -> SimulationResult:
    """The reference run of ``scenario`` on the bundle's numbers; ``draws`` is the mode of
    both the disturbance and the noise draws (``"off"``, ``"uniform"``, ``"vertices"``).
    ``wrap_planner`` replaces the planner by ``wrap_planner(planner)`` (fault injection).
    ``waveoff``: fly the wave-off of :mod:`rompc_core.waveoff` (climb at
    ``climb_rate`` m/s) when the QP cannot be used, as the MPC node does; else a failure
    of the first QP raises (RuntimeError). The commands travel as ``trim + u``, as on
    the graph (``simulate``'s ``command_offset``), so a lockstep graph reproduces this
    run exactly. ``plant``: another plant with the FOM's state (the nonlinear one,
    :mod:`rompc_core.nonlinear_plant`) instead of the bundle's linear FOM."""
    parts = loop_parts(b)
    law = WaveOff.from_planner(parts.planner, b.dt, climb_rate) if waveoff else None
    planner = parts.planner if wrap_planner is None else wrap_planner(parts.planner)
    mode = draws
    return simulate(
        parts.plant if plant is None else plant,
        parts.estimator,
        parts.nominal,
        parts.law,
        planner,
        scenario_from_bundle(b, scenario) if isinstance(scenario, str) else scenario,
        duration,
        steps_per_solve=b.substeps,
        disturbance=mode,
        noise=mode,
        d_max=b.d_box,
        v_max=b.v_box,
        rng=seed,
        waveoff=law,
        max_fallbacks=max_fallbacks,
        command_offset=b.trim,
    )


def fly_approach(b: ControllerBundle, spec, draws: str = "uniform"):
    """``(setup, SimulationResult)`` of one carrier approach (scenario L,
    :mod:`rompc_core.landing_scenario`, spec ``spec``): its wind and deck, the wave-off
    decision and the MPC's wave-off, ``draws`` for the paper's disturbance and noise, all
    from ``spec.seed``; the run the graph's scenario L reproduces and the landing campaign
    flies (``offline.landing.run``)."""
    from rompc_core.landing_scenario import landing_setup

    setup = landing_setup(b, spec)
    q = loop_parts(b)
    res = simulate(
        q.plant, q.estimator, q.nominal, q.law, q.planner, setup.scenario, setup.duration,
        steps_per_solve=b.substeps, disturbance=draws, noise=draws, d_max=b.d_box,
        v_max=b.v_box, rng=spec.seed, wind=setup.wind, approach=setup.approach,
        waveoff=WaveOff.from_planner(q.planner, b.dt), command_offset=b.trim,
    )  # fmt: skip
    return setup, res


def scenario_report(
    b: ControllerBundle,
    out_dir: Path,
    seed: int = 0,
    duration: float = 40.0,
    lqr: ControllerBundle | None = None,
) -> tuple[dict, str]:
    """The four runs on ``b``; with ``lqr`` (the bundle of the LQR gains, when ``b`` has
    optimised ones) each run is flown on it too, for the settling times side by side."""
    constraints = named(np.concatenate([b.z_box, b.u_box]))
    tightened = named(np.concatenate([b.z_tight, b.u_tight]))
    bounds = named(b.error_bound)
    section: dict = {}
    lines = [
        "## Closed-loop scenarios (reference simulator)",
        "",
        (
            "FOM by backward Euler at 0.01 s (convolution form), estimator and nominal ROM "
            f"every 0.01 s, QP every {b.substeps} steps; {duration:g} s after the MPC takes "
            "over (scenario B starts 50 s earlier). Disturbed runs draw d and v uniformly in "
            f"their boxes every step (seed {seed} + run index)."
        ),
        "",
        (
            "| run | converged | violated | smallest margin (SI: m, rad, m/s, rad/s, N, N m) | "
            "max error / bound (every substep) | plans in tightened sets | settling s"
            + (" (LQR gains)" if lqr is not None else "")
            + " | QP median ms | wall s |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for idx, (key, disturbed) in enumerate(RUNS):
        t0 = time.perf_counter()
        try:
            res = fly(b, key[0], "uniform" if disturbed else "off", duration, seed + idx)
        except PlanFailed as exc:  # the guarantee's precondition fails: reported, not raised
            section[key] = infeasible_run(exc)
            cells = f"NO: first QP {exc.status} at substep {exc.step} |" + " |" * 7
            lines.append(f"| {key} | {cells}")
            log.error("scenario %s: %s", key, exc)
            continue
        wall = time.perf_counter() - t0
        m = metrics(res, constraints=constraints, bounds=bounds, bounds_at="all")
        viol = plan_violation(res, b)
        solve_ms = 1e3 * np.asarray(res.solve_seconds) if len(res.solve_seconds) else [np.nan]
        entry = {
            "first_qp_feasible": True,
            "converged": m["converged"],
            "violated": m["violated"],
            "min_margin": m["min_margin"],
            "max_abs_error_over_bound": m["max_abs_error_over_bound"],
            "nominal_plan_max_violation_of_tightened": viol,
            "planner_failures": m["planner_failures"],
            "qp_ms": {
                "median": float(np.median(solve_ms)),
                "max": float(np.max(solve_ms)),
            },
            "wall_seconds": wall,
            "settling_time_s": settling_time(res),
            "figure": f"scenario_{key}.png",
        }
        if lqr is not None:
            try:
                ref = fly(lqr, key[0], "uniform" if disturbed else "off", duration, seed + idx)
            except PlanFailed:  # LQR's tube leaves no room where the designed one does
                entry["settling_time_lqr_s"], entry["converged_lqr"] = None, False
            else:
                entry["settling_time_lqr_s"] = settling_time(ref)
                entry["converged_lqr"] = metrics(ref, constraints=constraints)["converged"]
        section[key] = entry
        plot_scenario(
            res,
            out_dir / entry["figure"],
            constraints=constraints,
            tightened=tightened,
            title=f"Scenario {key.replace('_', ' ')} (thin lines: QP plans every 2 s)",
            plan_every=40,
        )
        worst = min(
            (k for k in m["min_margin"] if not k.endswith("_deg")), key=lambda k: m["min_margin"][k]
        )
        ratio = max(m["max_abs_error_over_bound"].items(), key=lambda kv: kv[1])
        lines.append(
            f"| {key} | {'yes' if m['converged'] else 'NO'} | "
            f"{'YES' if m['violated'] else 'no'} | {worst}: {m['min_margin'][worst]:.3g} | "
            f"{ratio[0]}: {ratio[1]:.2f} | {'yes' if viol <= 1e-7 else f'NO ({viol:.2e})'} | "
            f"{_settling_cell(entry)} | {entry['qp_ms']['median']:.2f} | {wall:.1f} |"
        )
        log.info("scenario %s: converged %s, violated %s", key, m["converged"], m["violated"])
    lines.append("")
    if infeasible_runs(section):
        lines += [
            (
                "**A first QP is infeasible**: the state handed to the MPC is outside the "
                "feasible set of the tightened problem, so the guarantee's precondition "
                "fails and the run is not flown (the MPC node would wave off). The "
                "tightening above is what leaves no room."
            ),
            "",
        ]
    for key, _ in RUNS:
        if section[key]["figure"] is not None:
            lines += [f"![Scenario {key}]({section[key]['figure']})", ""]
    return section, "\n".join(lines)


def infeasible_run(exc: PlanFailed) -> dict:
    """The entry of a run whose first QP failed (``first_qp_feasible`` false): nothing
    was flown, so it has no margins, settling time or figure."""
    return {
        "first_qp_feasible": False,
        "failure": str(exc),
        "failed_step": exc.step,
        "converged": False,
        "violated": None,
        "settling_time_s": None,
        "figure": None,
    }


def infeasible_runs(section: dict) -> list[str]:
    """The runs of a ``scenarios`` section whose first QP failed."""
    return [key for key, entry in section.items() if not entry["first_qp_feasible"]]


def _settling_cell(entry: dict) -> str:
    def fmt(t: float | None) -> str:
        return "never" if t is None else f"{t:.1f}"

    cell = fmt(entry["settling_time_s"])
    if "settling_time_lqr_s" in entry:
        cell += f" ({fmt(entry['settling_time_lqr_s'])})"
    return cell


def handover_report(b: ControllerBundle) -> tuple[dict, str]:
    """The ``handover`` section: scenario B's hand-over, proven for every disturbance and
    noise history (:mod:`offline.synthesis.handover`)."""
    cert = handover_certificate(b)
    x0 = cert.xbar0
    lines = [
        "## Scenario B's hand-over (proven, not sampled)",
        "",
        (
            f"Before t = 0 the nominal ROM flies the ROM's steady state of the V = 35 m/s, "
            f"gamma = -2 deg flight for {cert.lead_seconds:g} s and eq. (16) flies the plant "
            "along it, so the state handed to the MPC does not depend on the disturbances or "
            'the noise (docs/synthesis.md, "Scenario B\'s hand-over").'
        ),
        "",
        f"- **{'holds' if cert.holds else 'DOES NOT HOLD'}**",
        (
            f"- x_bar(0): dp = ({x0[0]:.2g}, {x0[1]:.2g}) m, dtheta {np.degrees(x0[2]):.3f} deg, "
            f"velocity ({x0[3]:.3f}, {x0[4]:.3f}) m/s"
        ),
        (
            f"- first QP: feasible with every row at least {cert.first_qp_margin:.3g} of its "
            f"bound away ({cert.first_qp_tightest}; an LP over the QP's rows, re-evaluated); "
            f"x_bar(0) inside the tightened state set by {cert.state_margin_t0:.3g} of it"
        ),
        (
            f"- pre-intercept nominal inside the error bounds' box: largest use "
            f"{cert.r_box_usage:.3g} ({cert.r_box_usage_name})"
        ),
        (
            f"- initial error (FOM steady state - V x ROM steady state): rigid "
            f"{cert.initial_error_rigid:.1e}, fluid {cert.initial_error_fluid_rel:.1e} "
            f"(relative); ROM against FOM steady input: {cert.ubar_minus_u_fom:.1e}"
        ),
        "",
    ]
    return cert.as_dict(), "\n".join(lines)
