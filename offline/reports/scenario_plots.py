"""Figures of a closed-loop run like the paper's Figs. 6-9 (PNG, matplotlib Agg).

Eight panels: the six rigid-body states (angles in degrees) and the two inputs.
Lines: the FOM (true state and applied command ``u``), the nominal ROM ``x_bar``
(and ``u_bar``) and the estimate ``x_hat``; the original constraints as dashed
lines and, if given, the tightened ones as dotted lines; for scenario B the
pre-intercept phase (``t < 0``) shaded.  Optionally every ``plan_every``-th MPC plan
is drawn as a thin line from its solve time.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rompc_core.simulator import ANGLE_NAMES, SimulationResult
from rompc_core.vehicle import INPUTS, RIGID_STATES

LABELS = {
    "dp_x": r"$\delta p_x$ (m)",
    "dp_z": r"$\delta p_z$ (m)",
    "dtheta": r"$\delta\theta$ (deg)",
    "dp_x_dot": r"$\delta\dot p_x$ (m/s)",
    "dp_z_dot": r"$\delta\dot p_z$ (m/s)",
    "dtheta_dot": r"$\delta\dot\theta$ (deg/s)",
    "dT_c": r"$\delta T_c$ (N)",
    "dM_c": r"$\delta M_c$ (N m)",
}
# panel order: positions/angle in the left column, their rates on the right, inputs last
PANELS = ("dp_x", "dp_x_dot", "dp_z", "dp_z_dot", "dtheta", "dtheta_dot", "dT_c", "dM_c")


def _scale(name: str) -> float:
    return float(np.degrees(1.0)) if name in ANGLE_NAMES else 1.0


def plot_scenario(
    result: SimulationResult,
    path: str | Path,
    constraints: Mapping[str, float] | None = None,
    tightened: Mapping[str, float] | None = None,
    title: str | None = None,
    plan_every: int = 0,
) -> Path:
    """Write the 8-panel figure of ``result`` to ``path`` (PNG); bounds in SI units."""
    path = Path(path)
    fig, axes = plt.subplots(4, 2, figsize=(11, 10), sharex=True)
    t, tu = result.t, result.t_u
    series = {}
    for i, name in enumerate(RIGID_STATES):
        series[name] = (result.xi[:, i], result.xbar[:, i], result.xhat[:, i], t)
    for i, name in enumerate(INPUTS):
        series[name] = (result.u[:, i], result.ubar[:, i], None, tu)
    state_index = {name: i for i, name in enumerate(RIGID_STATES)}
    input_index = {name: i for i, name in enumerate(INPUTS)}
    for ax, name in zip(axes.ravel(), PANELS, strict=True):
        sc = _scale(name)
        true, nominal, estimate, tt = series[name]
        if plan_every > 0 and result.plan_k.size:
            for jj in range(0, result.plan_k.size, plan_every):
                k = int(result.plan_k[jj])
                if name in state_index:
                    vals = result.x_plan[jj, :, state_index[name]]
                else:
                    vals = result.u_plan[jj, :, input_index[name]]
                tp = t[k] + result.dt * result.steps_per_solve * np.arange(vals.size)
                ax.plot(tp, sc * vals, color="tab:red", lw=0.5, alpha=0.3)
        ax.plot(
            tt, sc * true, color="k", lw=1.2, label="FOM (true)" if estimate is not None else "u"
        )
        ax.plot(tt, sc * nominal, color="tab:red", lw=1.0, ls="--",
                label="ROM nominal" if estimate is not None else r"$\bar u$")  # fmt: skip
        if estimate is not None:
            ax.plot(tt, sc * estimate, color="tab:blue", lw=0.8, alpha=0.8, label="estimate")
        for bounds, style, label in (
            (constraints, {"color": "0.4", "ls": "--", "lw": 0.9}, "constraint"),
            (tightened, {"color": "tab:orange", "ls": ":", "lw": 1.1}, "tightened"),
        ):
            if bounds is not None and name in bounds:
                b = sc * float(bounds[name])
                ax.axhline(b, **style, label=label)
                ax.axhline(-b, **style)
        if t[0] < 0.0:
            ax.axvspan(t[0], 0.0, color="0.85", alpha=0.5, lw=0)
        ax.set_ylabel(LABELS[name])
        ax.grid(True, lw=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[-1, 0].legend(loc="best", fontsize=8)
    fig.suptitle(title or f"scenario {result.meta.get('scenario', '')}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
