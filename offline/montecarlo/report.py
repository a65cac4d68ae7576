"""Aggregate a campaign's records into ``montecarlo.json``, a Markdown table and a
histogram of margins (DESIGN.md §8: ``runs``, ``violations`` and, per row,
``max_observed_over_bound``).

Per tightening row ``i`` (Table 1 analogue, DESIGN.md §5): ``max_observed`` is the
largest ``|H^f e|`` (states) or ``|K d|`` (inputs) seen at any 0.01 s substep in any
run, ``max_observed_over_bound`` that divided by the error bound ``Delta_i``
(``..._all_substeps`` the same figure under the name the guarantee issue uses,
``..._at_samples`` at the MPC sample times only).

A run **fails** the approach when it left an original constraint, waved off (a wave-off
is a go-around, flown to the end and held to its own constraints, but the landing
approach was abandoned), could not be flown to the end (for instance the first QP at
t = 0 infeasible), or an error exceeded its bound at some substep.  The guarantee holds
(``guarantee_holds``) when no run failed.  With zero failures in N runs the failure
probability is below ``1 - 0.05^(1/N)`` at 95 % confidence (the one-sided
Clopper-Pearson bound, in general ``beta.ppf(0.95, f + 1, N - f)`` for f failures):
``confidence`` says so per scenario and over all runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offline.reports.scenario_report import NAMES, named
from offline.reports.tightening_report import UNITS
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.simulator import NO_PLAN_TO_SHIFT

FIGURE = "montecarlo_margins.png"


# simulate()'s message when the first QP (at t = 0) has no solution: the nominal state
# handed to the MPC lies outside its feasible set, the precondition of the guarantee
FIRST_QP_INFEASIBLE = NO_PLAN_TO_SHIFT  # in the message of simulate's PlanFailed


CONFIDENCE = 0.95


def _waved(r: dict[str, Any]) -> bool:
    return bool(r["result"].get("waved_off", False))


def error_kind(message: str) -> str:
    """``"first_qp_infeasible"`` or ``"simulation_error"`` for a failed run's message."""
    return "first_qp_infeasible" if FIRST_QP_INFEASIBLE in message else "simulation_error"


def failure_reasons(r: dict[str, Any]) -> list[str]:
    """Why run record ``r`` failed the approach (module docstring); [] when it did not."""
    res = r["result"]
    if "error" in res:
        return [error_kind(res["error"])]
    why = []
    if res["violations"]:
        why.append("violation")
    if _waved(r):
        why.append("waveoff")
    if any(v > 1.0 for v in res["max_abs_error_over_bound"].values()):
        why.append("error_over_bound")
    return why


def confidence(runs: int, failures: int, level: float = CONFIDENCE) -> dict[str, Any]:
    """One-sided Clopper-Pearson upper bound of the failure probability (module docstring)."""
    from scipy.stats import beta

    upper = 1.0 if failures >= runs else float(beta.ppf(level, failures + 1, runs - failures))
    statement = (
        f"{failures} failures in {runs} flights: the failure probability is below "
        f"{100.0 * upper:.3g} % at {100.0 * level:g} % confidence, so at least "
        f"{100.0 * (1.0 - upper):.4g} % of flights keep the guarantee"
    )
    if failures == 0:
        statement += f" (1 - {1.0 - level:g}^(1/{runs}))"
    return {
        "level": level,
        "runs": runs,
        "failures": failures,
        "failure_probability_upper": upper,
        "success_probability_lower": 1.0 - upper,
        "statement": statement,
    }


def _block(records: list[dict[str, Any]], bounds: dict[str, float]) -> dict[str, Any]:
    """Summary of ``records`` (one scenario or all); the per-row figures cover the runs
    flown to the end on the approach, the others are counted by kind."""
    flown = [r for r in records if "error" not in r["result"]]
    ok = [r for r in flown if not _waved(r)]  # stayed on the approach
    waved = [
        {
            "scenario": r["scenario"],
            "index": r["index"],
            "draws": r["result"]["draws"],
            "time": r["result"]["waveoff_time"],
            "reason": r["result"]["waveoff_reason"],
            "climb_m": r["result"]["waveoff_climb_m"],
            "violations": r["result"]["violations"],
        }
        for r in flown
        if _waved(r)
    ]
    errors = [
        {
            "scenario": r["scenario"],
            "index": r["index"],
            "draws": r["result"]["draws"],
            "kind": error_kind(r["result"]["error"]),
            "error": r["result"]["error"],
        }
        for r in records
        if "error" in r["result"]
    ]
    failed = [
        {"scenario": r["scenario"], "index": r["index"], "why": why}
        for r in records
        if (why := failure_reasons(r))
    ]
    out: dict[str, Any] = {
        "runs": len(records),
        "flown": len(flown),
        "errors": len(errors),
        "waveoffs": len(waved),
        "waveoff_runs": waved,
        "first_qp_infeasible": sum(1 for e in errors if e["kind"] == "first_qp_infeasible")
        + sum(1 for w in waved if w["reason"].startswith("first QP failed")),
        "error_runs": errors,
        "violations": sum(1 for r in flown if r["result"]["violations"]),
        "violations_per_constraint": {
            name: sum(1 for r in flown if name in r["result"]["violations"]) for name in NAMES
        },
        "errors_over_bound": sum(1 for f in failed if "error_over_bound" in f["why"]),
        "failures": len(failed),
        "failed_runs": failed,
        "guarantee_holds": bool(records) and not failed,
        "confidence": confidence(len(records), len(failed)),
        "converged": sum(1 for r in ok if r["result"]["converged"]),
        "planner_failures": sum(r["result"]["planner_failures"] for r in ok),
        "draws": {
            mode: sum(1 for r in records if r["result"]["draws"] == mode)
            for mode in ("uniform", "vertices")
        },
    }
    if not ok:
        return out
    ratio, ratio_samples, worst, margin = {}, {}, {}, {}
    for name in NAMES:
        vals = [r["result"]["max_abs_error_over_bound"][name] for r in ok]
        j = int(np.argmax(vals))
        ratio[name] = float(vals[j])
        worst[name] = {"scenario": ok[j]["scenario"], "index": ok[j]["index"]}
        ratio_samples[name] = float(
            max(r["result"]["max_abs_error_over_bound_at_samples"][name] for r in ok)
        )
        margin[name] = float(min(r["result"]["min_margin"][name] for r in ok))
    out |= {
        "max_observed_over_bound": ratio,
        "max_observed_over_bound_all_substeps": dict(ratio),
        "max_observed_over_bound_at_samples": ratio_samples,
        "max_observed": {k: ratio[k] * bounds[k] for k in NAMES},
        "worst_run": worst,
        "min_margin": margin,
        "nominal_plan_max_violation_of_tightened": float(
            max(r["result"]["nominal_plan_max_violation_of_tightened"] for r in ok)
        ),
    }
    return out


def aggregate(records: list[dict[str, Any]], b: ControllerBundle) -> dict[str, Any]:
    """The ``montecarlo.json`` content for ``records`` (all scenarios, then per scenario)."""
    bounds = named(b.error_bound)
    original = named(np.concatenate([b.z_box, b.u_box]))
    tightened = named(np.concatenate([b.z_tight, b.u_tight]))
    total = _block(records, bounds)
    rows = [
        {
            "name": name,
            "original": original[name],
            "tightened": tightened[name],
            "bound": bounds[name],
            "max_observed": total.get("max_observed", {}).get(name),
            "max_observed_over_bound": total.get("max_observed_over_bound", {}).get(name),
            "max_observed_over_bound_at_samples": total.get(
                "max_observed_over_bound_at_samples", {}
            ).get(name),
            "min_margin": total.get("min_margin", {}).get(name),
        }
        for name in NAMES
    ]
    scen = sorted({r["scenario"] for r in records})
    per = {s: _block([r for r in records if r["scenario"] == s], bounds) for s in scen}
    return total | {
        "rows": rows,
        "per_scenario": per,
        "all_runs_flown": total["errors"] == 0,
        "units": "SI (m, rad, m/s, rad/s, N, N m)",
    }


def plot_margins(records: list[dict[str, Any]], b: ControllerBundle, path: Path) -> None:
    """Per row, the histogram over runs of ``max observed / bound`` (log scale; the
    margin of the guarantee is the distance to 1, beyond which it would be broken), by
    scenario; last panel: each run's smallest margin to the original constraints, as a
    fraction of the constraint (the runs that stayed on the approach)."""
    ok = [r for r in records if "error" not in r["result"] and not _waved(r)]
    scen = sorted({r["scenario"] for r in ok})
    original = named(np.concatenate([b.z_box, b.u_box]))
    fig, axes = plt.subplots(3, 3, figsize=(12, 9), constrained_layout=True)
    ratios = [r["result"]["max_abs_error_over_bound"][n] for r in ok for n in NAMES]
    low = min([1e-3, *(v for v in ratios if v > 0.0)])
    bins = np.geomspace(low, 2.0, 61)
    for ax, name in zip(axes.flat, NAMES, strict=False):
        for s in scen:
            vals = [r["result"]["max_abs_error_over_bound"][name] for r in ok if r["scenario"] == s]
            ax.hist(np.clip(vals, low, 2.0), bins=bins, alpha=0.6, label=f"scenario {s}")
        ax.set_xscale("log")
        ax.axvline(1.0, color="r", lw=1.0, label="bound")
        ax.set_title(f"{name}: max |error| / bound", fontsize=9)
    ax = axes.flat[len(NAMES)]
    for s in scen:
        vals = [
            min(r["result"]["min_margin"][n] / original[n] for n in NAMES)
            for r in ok
            if r["scenario"] == s
        ]
        ax.hist(vals, bins=np.linspace(-0.1, 1.0, 45), alpha=0.6, label=f"scenario {s}")
    ax.axvline(0.0, color="r", lw=1.0)
    ax.set_title("smallest constraint margin / constraint", fontsize=9)
    axes.flat[0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("ratio" if ax is not axes.flat[len(NAMES)] else "margin (fraction)")
    for ax in axes[:, 0]:
        ax.set_ylabel("runs")
    fig.suptitle(f"Monte Carlo: error / bound per row and constraint margins ({len(ok)} runs)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cell(name: str, value: float | None) -> str:
    if value is None:
        return "-"
    unit, scale = UNITS[name]
    return f"{value * scale:.3g} {unit}"


def markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    """The report section: campaign, guarantee verdict, per-row table, figure."""
    per = summary["per_scenario"]
    scen = list(per)
    counts = ", ".join(f"{s}: {per[s]['runs']}" for s in scen)
    lines = [
        "## Monte Carlo check of the guarantees",
        "",
        (
            f"{summary['runs']} runs ({counts}), "
            f"{meta['duration']:g} s after the MPC takes over (scenario B starts 50 s earlier); "
            f"d and v drawn every 0.01 s in their boxes, uniformly or (fraction "
            f"{meta['vertex_fraction']:g} of the runs, {summary['draws']['vertices']} here) at "
            f"the box vertices; run i of scenario s seeded by (base seed {meta['base_seed']}, s, "
            f"i). Campaign {meta['campaign_hash']}, {meta['executed']} runs run now and "
            f"{meta['reused']} reused, {meta['workers']} workers "
            f"({meta['scheduler'] or 'LocalCluster'}), {meta['wall_seconds']:.0f} s."
        ),
        "",
        (
            f"- flown to the end: {summary['flown']} of {summary['runs']}; violations of the "
            f"original constraints: **{summary['violations']}** runs; wave-offs: "
            f"**{summary['waveoffs']}**; first QP infeasible: "
            f"**{summary['first_qp_infeasible']}**; an error over its bound at some substep: "
            f"**{summary['errors_over_bound']}** runs; converged: {summary['converged']}; "
            f"planner failures after t = 0: {summary['planner_failures']}"
        ),
        (
            "- guarantee (every run flown to the end on the approach, no violation, every "
            "error below its bound at every substep): "
            f"**{'holds' if summary['guarantee_holds'] else 'DOES NOT HOLD'}** "
            f"({summary['failures']} failed runs)"
        ),
        *(f"- scenario {s}: {per[s]['confidence']['statement']}" for s in scen),
    ]
    if summary.get("handover"):
        h = summary["handover"]
        lines.append(
            "- scenario B's hand-over, proven for every d and v history "
            "(offline.synthesis.handover): "
            f"{'holds' if h['holds'] else 'DOES NOT HOLD'}; first QP margin "
            f"{h['first_qp_margin']:.3g} of the row bounds ({h['first_qp_tightest']}), "
            f"pre-intercept nominal at {h['r_box_usage']:.3g} of the error bounds' box"
        )
    if summary.get("waveoffs"):
        runs = ", ".join(
            f"{w['scenario']} {w['index']} ({w['draws']}, t = {w['time']:g} s, climbed "
            f"{w['climb_m']:.0f} m{', VIOLATED ' + '/'.join(w['violations']) if w['violations'] else ''})"
            for w in summary["waveoff_runs"]
        )
        lines.append(
            f"- **waved off** (failed approaches): {summary['waveoffs']} runs abandoned the "
            "approach and flew the climb-out law (rompc_core.waveoff), held to the "
            "go-around's constraints; not in the ratios: " + runs
        )
    if summary["errors"]:
        by_kind = {}
        for e in summary["error_runs"]:
            by_kind.setdefault(e["kind"], []).append(f"{e['scenario']} {e['index']} ({e['draws']})")
        for kind, runs in by_kind.items():
            what = (
                "**first QP infeasible at t = 0** (the nominal state handed over to the MPC "
                "lies outside the QP's feasible set, the precondition of the guarantee; the "
                "run stops there)"
                if kind == "first_qp_infeasible"
                else "**simulation failed**"
            )
            lines.append(f"- {what}: {len(runs)} runs: {', '.join(runs)}")
    lines += [
        "",
        (
            "| row | original | error bound (Table 1) | max observed | max observed / bound | "
            + " | ".join(f"ratio {s}" for s in scen)
            + " | at the MPC samples | smallest margin to original |"
        ),
        "|---" * (6 + len(scen) + 1) + "|",
    ]
    for row in summary["rows"]:
        name = row["name"]
        ratio = row["max_observed_over_bound"]
        cells = [
            f"\\|{name}\\|",
            _cell(name, row["original"]),
            _cell(name, row["bound"]),
            _cell(name, row["max_observed"]),
            "-" if ratio is None else f"{ratio:.3f}",
            *(
                f"{per[s].get('max_observed_over_bound', {}).get(name, float('nan')):.3f}"
                for s in scen
            ),
            f"{summary.get('max_observed_over_bound_at_samples', {}).get(name, float('nan')):.3f}",
            _cell(name, row["min_margin"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        (
            "Max observed: the largest |H^f e| (states, e = x^f - V x_bar at the same "
            "substep) or |K d| (inputs, d = x_hat - x_bar) over every 0.01 s substep, where "
            "the bounds hold; 'at the MPC samples' is the same ratio at the sample times "
            "only, for information."
        ),
        "",
        f"![Monte Carlo margins]({FIGURE})",
        "",
    ]
    return "\n".join(lines)
