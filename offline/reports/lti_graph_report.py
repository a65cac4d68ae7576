"""The ``graph`` section of a generic LTI plant flown on the ROS 2 node graph, read back
from its MCAP recording and compared with the reference simulator.

The recording (``offline.reports.graph_report.main`` calls this for an
``lti-controller`` bundle) gives, per substep ``k``, the plant's ground truth (its
noiseless output ``C x_k + D u_{k-1} + Dw d_{k-1}``), the applied command ``u_k``, the
estimate ``x_hat_k`` and the controller's nominal state ``x_bar_k``; per MPC step ``j``,
the plan and ``u_bar_j`` with the MPC's mode. :func:`offline.lti.scenario.fly_lti` flies
the same scenario with the same seed (the plant's disturbance and noise draws are the
simulator's, ``rompc_core.plant_loop``), and :func:`offline.lti.scenario.scenario_figures`
scores the *recorded* flight: every constrained output and input over its constraint,
every error over its bound (eq. 14's tightening, all substeps), the recorded plans
against the tightened rows. The disturbance ``d`` of those figures is the reference's:
it is no topic, and the two are the same draws (the lockstep equivalence checks it).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from msgs_util import convert
from msgs_util.wire import Wire
from offline.reports.graph_report import (
    authentic_recording,
    last_statuses,
    plant_timing,
    recorded_steps,
    recording_line,
    save_figure,
    timing_line,
)
from rompc_core.lti_bundle import LTIControllerBundle
from uav_rompc.mcap_bag import mcap_file, read_bag


def _rows(series: dict[int, tuple], steps: int, topic: str, gaps: dict | None) -> np.ndarray:
    """Rows 0..steps-1 of ``series`` (one value per substep). A missing substep is a
    ValueError, or with ``gaps`` (realtime: a skipped or lost one) the previous value,
    counted in ``gaps[topic]``."""
    missing = [k for k in range(steps) if k not in series]
    if missing and (gaps is None or 0 in missing):
        raise ValueError(
            f"{topic}: {len(missing)} of {steps} substeps missing from the recording "
            f"(first {missing[:5]})"
        )
    if gaps is not None:
        gaps[topic] = len(missing)
    rows, last = [], None
    for k in range(steps):
        last = series[k][0] if k in series else last
        rows.append(last)
    return np.array(rows)


def recorded_flight(
    recording: dict,
    b: LTIControllerBundle,
    ref,
    gaps: dict | None = None,
    garbage: Counter | None = None,
):
    """The reference ``SimulationResult`` with every recorded signal in place of the
    simulator's: ground truth, applied commands, estimates, nominal states and inputs,
    plans and their verdicts (``d``, ``v`` and the time axis stay the reference's).
    ``gaps``: fill substeps missing from the recording (:func:`_rows`), else ValueError;
    ``garbage``: counts the recorded messages left out
    (:func:`offline.reports.graph_report.recorded_steps`)."""
    n, m, p = ref.xhat.shape[1], ref.u.shape[1], ref.xi.shape[1]
    horizon, h_ns, tag = b.horizon, round(b.h * 1e9), b.bundle_id
    wire = Wire("lti", p, m, tag)  # a message of another bundle is garbage
    steps = ref.u.shape[0]  # substeps flown; the states have one row more
    garbage = Counter() if garbage is None else garbage

    def steps_of(topic, decode):
        # up to a horizon past the end: the MPC plans ahead, the controller's last
        # nominal state is one substep past it; what is there is not used
        slack = horizon * b.substeps
        return recorded_steps(recording, topic, decode, h_ns, steps + slack, garbage)

    truth = steps_of("/ground_truth", wire.measurement_of)
    applied = steps_of("/applied_command", wire.command_of)
    est = steps_of("/estimate", lambda d: convert.estimate_of(d, n, bundle=tag))
    nom = steps_of("/nominal_state", lambda d: convert.nominal_state_of(d, n, bundle=tag))
    inputs = steps_of("/nominal_input", lambda d: convert.nominal_input_of(d, m, n, bundle=tag))
    plans = steps_of("/plan", lambda d: convert.plan_of(d, n, m, horizon, bundle=tag))
    grid = sorted(k for k in inputs if k < steps)  # the MPC plans ahead of the run's end
    if not grid:
        raise ValueError("the recording has no plan")
    ubar = np.empty((steps, m))
    for j, k0 in enumerate(grid):
        k1 = grid[j + 1] if j + 1 < len(grid) else steps
        ubar[k0:k1] = inputs[k0][0]
    missing = [k for k in grid if k not in plans]
    if missing:
        raise ValueError(f"/plan: no plan for the MPC steps at substeps {missing[:5]}")
    return replace(
        ref,
        xi=_rows(truth, steps + 1, "/ground_truth", gaps),
        u=_rows(applied, steps, "/applied_command", gaps),
        xhat=_rows(est, steps + 1, "/estimate", gaps),
        xbar=_rows(nom, steps + 1, "/nominal_state", gaps),
        ubar=ubar,
        x_plan=np.stack([plans[k][2] for k in grid]),
        u_plan=np.stack([plans[k][1] for k in grid]),
        plan_ok=np.array([inputs[k][2] == 0 for k in grid]),
    )


def lti_graph_section(
    bag: Path, b: LTIControllerBundle, duration: float, seed: int, draws: str, mode: str
) -> tuple[dict, str, dict]:
    """The section, its Markdown and its files (``figure``) of one recorded LTI graph run.

    ``equivalence_max_abs_diff`` (lockstep; realtime: ``difference_from_reference``) is the
    largest difference over ground truth, applied commands, estimates and nominal states.
    In lockstep every substep must be in the recording; in realtime a missing one (a
    skipped substep) holds the previous value, counted in ``missing_substeps``.
    """
    from offline.lti.scenario import fly_lti, scenario_figures

    unauthenticated: Counter = Counter()
    rec = authentic_recording(read_bag(bag, decode=False), bag, unauthenticated)
    ref = fly_lti(b, disturbance=draws, noise=draws, seed=seed, duration=duration)
    gaps: dict | None = None if mode == "lockstep" else {}
    garbage: Counter = Counter()
    flown = recorded_flight(rec, b, ref, gaps, garbage)
    diffs = {
        name: float(np.max(np.abs(getattr(flown, name) - getattr(ref, name))))
        for name in ("xi", "u", "xhat", "xbar", "ubar")
    }
    diff = max(diffs.values())
    figures = scenario_figures(b, flown)
    worst = max(
        max(figures["max_abs_output_over_constraint"].values()),
        max(figures["max_abs_input_over_constraint"].values()),
    )
    counts = {topic: len(msgs) for topic, msgs in rec.items()}
    key = "equivalence_max_abs_diff" if mode == "lockstep" else "difference_from_reference"
    section = {
        "kind": "lti",
        "mode": mode,
        "scenario": "spec",
        "mcap_path": str(mcap_file(bag)),
        "messages": counts,
        "ground_truth_samples": int(flown.xi.shape[0]),
        key: diff,
        f"{key}_by_signal": diffs,
        "violated": bool(worst > 1.0),
        **({} if gaps is None else {"missing_substeps": gaps}),
        "recorded_garbage": dict(garbage),
        "recorded_unauthenticated": dict(unauthenticated),
        "error_within_bound": bool(max(figures["max_abs_error_over_bound"].values()) <= 1.0),
        **figures,
    }
    health = last_statuses(bag)
    section["node_status"] = health
    section.update(plant_timing(health))
    names = list(b.meta["output_names"])
    t = flown.t
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    for i in b.constrained:
        i = int(i)
        axes[0].plot(t, flown.xi[:, i], lw=1.2, label=f"{names[i]} (graph, MCAP)")
        axes[0].plot(t, ref.xi[:, i], "k--", lw=0.7)
    for j in range(flown.u.shape[1]):
        axes[1].plot(t[:-1], flown.u[:, j], lw=1.2, label=f"u{j} (graph, MCAP)")
        axes[1].plot(t[:-1], ref.u[:, j], "k--", lw=0.7)
    for ax, box in ((axes[0], b.z_box), (axes[1], b.u_box)):
        for v in np.asarray(box):
            ax.axhline(v, color="0.5", ls=":", lw=0.8)
            ax.axhline(-v, color="0.5", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("constrained outputs")
    axes[1].set_ylabel("inputs")
    axes[1].set_xlabel("t (s); dashed: the reference simulator")
    fig.suptitle(f"LTI plant on the ROS 2 graph ({mode}), read back from {mcap_file(bag).name}")
    figure = save_figure(fig, bag)
    section["figure"] = figure.name
    md = "\n".join(
        [
            f"## The LTI plant on the ROS 2 graph, {mode} (from the MCAP recording)",
            "",
            recording_line(section),
            "",
            f"Max |recorded - reference simulator| over ground truth, commands, estimates "
            f"and nominal states: {diff:.3g}"
            + ("." if mode == "lockstep" else " (realtime: not an equivalence)."),
            "",
            (
                f"Largest |output| and |input| over their constraints: {worst:.3g}; largest "
                f"error over its bound: {max(figures['max_abs_error_over_bound'].values()):.3g}"
                f"; plans solved {figures['plans_ok']} of {figures['plans']}."
            ),
            "",
            timing_line(section),
            "",
            f"![graph]({figure.name})",
            "",
        ]
    )
    return section, md, {"figure": figure}
