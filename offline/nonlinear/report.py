"""The ``nonlinear`` section: the unchanged controller on the nonlinear aircraft (issue 19).

Runs :mod:`offline.nonlinear.experiment` (open-loop convergence, the four scenario runs,
the offset sweep) on a controller bundle and its nonlinear aircraft file, and writes the
figures ``nonlinear_<run>.png`` (nonlinear and linear trajectories of each run),
``nonlinear_convergence.png`` and ``nonlinear_sweep.png``.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offline.nonlinear.experiment import (
    SWEEP_OFFSETS,
    experiment_tasks,
    run_tasks,
    sweep_name,
    sweep_summary,
    tightening_margins,
)
from offline.reports.scenario_plots import LABELS, _scale
from offline.reports.scenario_report import RUNS
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.vehicle import RIGID_STATES

log = logging.getLogger(__name__)


def _plot_run(key: str, t, xi, xi_linear, margin, path: Path) -> None:
    fig, axes = plt.subplots(3, 2, figsize=(10, 8), sharex=True)
    for i, name in enumerate(RIGID_STATES):
        ax = axes[i % 3, i // 3]
        s = _scale(name)
        ax.plot(t, s * xi[:, i], label="nonlinear plant", lw=1.2)
        ax.plot(t, s * xi_linear[:, i], "--", label="linear FOM", lw=1.0)
        ax2 = ax.twinx()
        ax2.plot(t, s * (xi[:, i] - xi_linear[:, i]), color="tab:red", lw=0.8)
        ax2.axhline(s * margin[i], color="tab:red", ls=":", lw=0.8)
        ax2.axhline(-s * margin[i], color="tab:red", ls=":", lw=0.8)
        ax2.tick_params(axis="y", colors="tab:red")
        ax.set_ylabel(LABELS[name])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(
        f"Scenario {key.replace('_', ' ')}: nonlinear and linear plant "
        "(red: difference, dotted: the row's tightening)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_convergence(conv: dict, path: Path) -> None:
    eps = np.asarray(conv["eps"])
    diff = np.asarray(conv["max_abs_difference"])
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(eps, diff, "o-", label=f"nonlinear - linear (slope {conv['slope']:.2f})")
    ax.loglog(eps, diff[-1] * (eps / eps[-1]) ** 2, "k:", label="slope 2")
    ax.set_xlabel(r"initial offset $\epsilon$ (1 = 1 deg pitch, 1 m/s sink)")
    ax.set_ylabel("max |difference| of the rigid-body states")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_sweep(sweep: dict, path: Path) -> None:
    runs = [r for r in sweep["runs"] if "failed" not in r]
    if not runs:
        return
    fig, ax = plt.subplots(figsize=(5, 4))
    s = np.array([r["size"] for r in runs])
    ax.loglog(s, [r["worst_over_tightening"] for r in runs], "o")
    for r in runs:
        ax.annotate(f"({r['dp_x']:g}, {r['dp_z']:g})", (r["size"], r["worst_over_tightening"]),
                    fontsize=7, textcoords="offset points", xytext=(4, 4))  # fmt: skip
    ax.axhline(1.0, color="k", ls=":")
    ax.set_xlabel("|initial offset| / |scenario A's| (labels: dp_x, dp_z in m)")
    ax.set_ylabel("max |nonlinear - linear| / tightening (worst state)")
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def nonlinear_report(
    b: ControllerBundle,
    aircraft_path: Path,
    out_dir: Path,
    seed: int = 0,
    duration: float = 40.0,
    sweep_offsets: tuple[tuple[float, float], ...] = SWEEP_OFFSETS,
    workers: int = 2,
    scheduler: str | None = None,
    runs: tuple[str, ...] = tuple(key for key, _ in RUNS),
) -> tuple[dict[str, Any], str]:
    """The ``nonlinear`` section and its Markdown (module docstring); ``runs``: which of
    the scenario report's runs (default all four; the sweep needs ``"A"``)."""
    t0 = time.perf_counter()
    if sweep_offsets and "A" not in runs:
        raise ValueError("nonlinear: the offset sweep needs run A (its own offset)")
    tasks = experiment_tasks(duration, seed, sweep_offsets, runs)
    results = run_tasks(b, aircraft_path, tasks, workers=workers, scheduler=scheduler)
    margin = tightening_margins(b)
    conv = results["open_loop"]["entry"]
    _plot_convergence(conv, out_dir / "nonlinear_convergence.png")
    steps: list[float] = []
    iterations: list[int] = []
    flown: dict[str, Any] = {}
    for key in runs:
        r = results[key]
        entry = r["entry"]
        if "failed" in entry:
            flown[key] = entry
            continue
        steps += entry.pop("step_seconds")
        iterations += entry.pop("iterations")
        flown[key] = entry
        _plot_run(key, r["t"], r["xi"], r["xi_linear"], margin, out_dir / f"nonlinear_{key}.png")
    sweep = None
    if sweep_offsets:
        by_offset = {}
        for dp in sweep_offsets:
            name = sweep_name(dp)
            entry = flown["A"] if name == "A" else results[name]["entry"]
            entry.pop("step_seconds", None)
            entry.pop("iterations", None)
            by_offset[(float(dp[0]), float(dp[1]))] = entry
        sweep = sweep_summary(b, by_offset)
        _plot_sweep(sweep, out_dir / "nonlinear_sweep.png")
    ms = 1e3 * np.asarray(steps)
    section: dict[str, Any] = {
        "plant": "backward Euler, chord Newton with Jacobian refreshes (rompc_core.nonlinear_plant)",
        "plant_step_ms": {
            "median": float(np.median(ms)),
            "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max()),
        }
        if ms.size
        else None,
        "newton_iterations_mean": float(np.mean(iterations)) if iterations else None,
        "convergence_slope": conv["slope"],
        "open_loop": conv,
        **flown,
        "tightening": dict(zip(RIGID_STATES, map(float, margin), strict=True)),
        "sweep": sweep,
        "duration_s": duration,
        "seed": seed,
        "seconds": time.perf_counter() - t0,
    }
    return section, _markdown(section)


def _markdown(s: dict[str, Any]) -> str:
    step = s["plant_step_ms"] or {"median": float("nan"), "p99": float("nan")}
    lines = [
        "## The controller on the nonlinear aircraft",
        "",
        (
            "The unchanged controller flies the nonlinear ALE Euler model coupled to the "
            "nonlinear rigid body (backward Euler at 0.01 s, chord Newton with exact Jacobian "
            f"refreshes): plant step median {step['median']:.1f} ms, p99 {step['p99']:.1f} ms, "
            f"{s['newton_iterations_mean'] or float('nan'):.2f} Newton iterations per step on "
            "average. "
            f"Open-loop convergence to the linear FOM: slope {s['convergence_slope']:.2f} "
            "(2 = the linear FOM is the linearisation)."
        ),
        "",
        (
            "| run | converged | violated | max error / bound (nonlinear; linear) | "
            "worst (nonlinear - linear) / tightening | step ms (median) | "
            "Newton its (mean, max) |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    keys = [key for key, _ in RUNS if key in s]
    for key in keys:
        e = s[key]
        if "failed" in e:
            lines.append(f"| {key} | - | - | failed: {e['failed']} | | | |")
            continue
        worst = max(e["max_abs_error_over_bound"].items(), key=lambda kv: kv[1])
        lin = e["max_abs_error_over_bound_linear"][worst[0]]
        diff = max(e["linearisation_over_tightening"].items(), key=lambda kv: kv[1])
        lines.append(
            f"| {key} | {'yes' if e['converged'] else 'NO'} | "
            f"{'YES' if e['violated'] else 'no'} | {worst[0]}: {worst[1]:.3f}; {lin:.3f} | "
            f"{diff[0]}: {diff[1]:.3g} | {e['plant_step_ms']['median']:.1f} | "
            f"{e['newton_iterations']['mean']:.2f}, {e['newton_iterations']['max']} |"
        )
    sweep = s.get("sweep")
    if sweep:
        lines += ["", "Offset sweep (scenario A from other initial offsets, undisturbed):", ""]
        lines += [
            "| dp_x, dp_z (m) | size | converged | violated "
            + "| worst (nonlinear - linear) / tightening |"
        ]
        lines += ["|---|---|---|---|---|"]
        for r in sweep["runs"]:
            head = f"| {r['dp_x']:g}, {r['dp_z']:g} | {r['size']:.2f} |"
            if "failed" in r:
                lines.append(f"{head} - | - | failed: {r['failed']} |")
                continue
            lines.append(
                f"{head} {'yes' if r['converged'] else 'NO'} | "
                f"{'YES' if r['violated'] else 'no'} | "
                f"{r['worst_state']}: {r['worst_over_tightening']:.3g} |"
            )
        if "exhausting_offset_m" in sweep:
            lines += [
                "",
                (
                    f"Fitted, the linearisation error alone would use up the tightening of "
                    f"{sweep['exhausting_state']} at {sweep['exhausting_size']:.1f} times "
                    f"the size of scenario A's offset ({sweep['exhausting_offset_m']:.0f} m)."
                ),
            ]
    lines += [""]
    for key in keys:
        if "failed" not in s[key]:
            lines += [f"![nonlinear {key}](nonlinear_{key}.png)", ""]
    lines += ["![convergence](nonlinear_convergence.png)", ""]
    if sweep:
        lines += ["![sweep](nonlinear_sweep.png)", ""]
    return "\n".join(lines)
