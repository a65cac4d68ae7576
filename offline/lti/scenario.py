"""The controller bundle of a generic LTI plant and its scenario, flown by the reference
simulator.

:func:`write_lti_bundle` writes the stage of :mod:`offline.lti.stage` as the bundle of
:mod:`rompc_core.lti_bundle`. The scenario is flown from that bundle
(:func:`fly_lti`): the plant starts at the steady state of a constant input ``u_s``
(the spec's ``scenario.steady_input``, ``A x_0 + B u_s = 0``), the estimator and the
nominal ROM at the ROM's, and the ROMPC (eq. 14) brings it to the origin. The loop is
:func:`rompc_core.simulator.simulate`, the one the UAV's reference runs and the nodes
use, with the parts of :func:`rompc_core.lti_bundle.lti_loop_parts`.
:func:`scenario_figures` measures what the guarantee says: the constraints hold,
every error stays below its bound at every substep, the nominal plans stay in the
tightened sets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.lti.spec import LTISpec, SpecError
from offline.lti.stage import LTIStage
from rompc_core.lti_bundle import (
    LTIControllerBundle,
    lti_loop_parts,
    lti_scenario,
    save_lti_bundle,
)
from rompc_core.nominal import NominalROM
from rompc_core.simulator import SimulationResult, simulate


def steady_states(stage: LTIStage, u_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plant's and the ROM's states at rest under ``u_s``."""
    fom = stage.fom
    x0 = spla.splu(sp.csc_matrix(fom.A)).solve(-(fom.B @ u_s))
    return x0, np.linalg.solve(stage.a, -(stage.b @ u_s))


def write_lti_bundle(
    stage: LTIStage, spec: LTISpec, path: str | Path, model: dict, config: dict
) -> None:
    """The bundle of :mod:`rompc_core.lti_bundle` from the stage (atomic write)."""
    if spec.steady_input is None:
        raise SpecError("spec: scenario.steady_input is needed for the bundle's scenario")
    h = spec.dt / spec.substeps
    sub_a, sub_b = NominalROM(stage.a, stage.b, dt=h).intersample_maps(spec.substeps)
    x0, xbar0 = steady_states(stage, np.asarray(spec.steady_input))
    fom, term, t = stage.fom, stage.terminal, stage.tightening
    nz = len(spec.constrained)
    arrays = {
        "fom_E": fom.E, "fom_A": fom.A, "fom_B": fom.B, "fom_Bw": fom.Bw, "fom_C": fom.C,
        "fom_D": fom.D, "fom_Dw": fom.Dw,
        "rom_A": stage.a, "rom_B": stage.b, "rom_C": stage.c, "rom_D": stage.d,
        "K": stage.K, "L": stage.L,
        "mpc_A": stage.Ad, "mpc_B": stage.Bd, "mpc_sub_A": sub_a, "mpc_sub_B": sub_b,
        "Q": stage.Q, "R": stage.R, "P": term.P, "K_t": term.K_t,
        "hx": stage.hx, "hx_rhs": stage.hx_rhs, "hu": stage.hu, "hu_rhs": stage.hu_rhs,
        "Gf": term.terminal_set.G, "gf": term.terminal_set.g,
        "constrained": np.asarray(spec.constrained, dtype=np.int64),
        "z_box": t.original[:nz], "u_box": t.original[nz:],
        "z_tight": t.tightened[:nz], "u_tight": t.tightened[nz:],
        "error_bound": t.difference,
        "d_box": np.asarray(spec.disturbance_box), "v_box": np.asarray(spec.noise_box),
        "scenario_x0": x0, "scenario_xbar0": xbar0,
    }  # fmt: skip
    meta = {
        "dt": spec.dt,
        "substeps": spec.substeps,
        "horizon": spec.horizon,
        "tau": spec.tau,
        "model": model,
        "input_names": list(fom.input_names) or [f"u{j}" for j in range(fom.m)],
        "output_names": list(fom.output_names) or [f"y{i}" for i in range(fom.p)],
        "row_names": list(t.names),
        "duration": spec.duration,
    }
    save_lti_bundle(path, arrays, meta, config)


def fly_lti(
    b: LTIControllerBundle,
    *,
    disturbance: str = "uniform",
    noise: str = "uniform",
    seed: int = 0,
    duration: float | None = None,
) -> SimulationResult:
    """The bundle's scenario (module docstring) for ``duration`` seconds (default the spec's)."""
    parts = lti_loop_parts(b)
    return simulate(
        parts.plant,
        parts.estimator,
        parts.nominal,
        parts.law,
        parts.planner,
        lti_scenario(b),
        float(b.meta["duration"]) if duration is None else duration,
        steps_per_solve=int(b.meta["substeps"]),
        disturbance=disturbance,
        noise=noise,
        d_max=np.asarray(b.d_box),
        v_max=np.asarray(b.v_box),
        rng=seed,
        on_failure="raise",
    )


def scenario_figures(b: LTIControllerBundle, res: SimulationResult) -> dict:
    """What the guarantee says, measured on ``res``: the largest |output| and |input|
    over their constraints, every error over its bound (all substeps), the nominal
    plans' largest violation of the tightened rows, and the final outputs."""
    rows = [int(i) for i in b.constrained]
    names = list(b.meta["row_names"])
    nz = len(rows)
    d_fom, dw_fom = np.asarray(b.fom_D), np.asarray(b.fom_Dw)
    # the plant's C x_k from its measurement C x_k + D u_{k-1} + Dw d_{k-1}; the
    # constrained output just after command k, C x_k + D u_k + Dw d_k (k < K)
    u_prev = np.vstack([np.zeros((1, res.u.shape[1])), res.u[:-1]])
    d_prev = np.vstack([np.zeros((1, res.d.shape[1])), res.d[:-1]])
    cx = res.xi[:-1] - u_prev @ d_fom.T - d_prev @ dw_fom.T
    z = (cx + res.u @ d_fom.T + res.d @ dw_fom.T)[:, rows]
    zbar = res.xbar[:-1] @ np.asarray(b.rom_C)[rows].T + res.ubar @ np.asarray(b.rom_D)[rows].T
    error = z - zbar
    u_err = res.control_error_term()
    bound = np.asarray(b.error_bound)
    plan_viol = 0.0
    for x_plan, u_plan in zip(res.x_plan, res.u_plan, strict=True):
        plan_viol = max(
            plan_viol,
            float((x_plan[1:] @ b.hx.T - b.hx_rhs).max(initial=0.0)),
            float((u_plan @ b.hu.T - b.hu_rhs).max(initial=0.0)),
        )
    m = res.u.shape[1]
    return {
        "max_abs_output_over_constraint": {
            names[i]: float(np.abs(z[:, i]).max() / b.z_box[i]) for i in range(nz)
        },
        "max_abs_input_over_constraint": {
            names[nz + j]: float(np.abs(res.u[:, j]).max() / b.u_box[j]) for j in range(m)
        },
        "max_abs_error_over_bound": {
            **{names[i]: float(np.abs(error[:, i]).max() / bound[i]) for i in range(nz)},
            **{names[nz + j]: float(np.abs(u_err[:, j]).max() / bound[nz + j]) for j in range(m)},
        },
        "nominal_plan_max_violation_of_tightened": plan_viol,
        "final_outputs": [float(v) for v in res.xi[-1]],
        "plans_ok": int(np.count_nonzero(res.plan_ok)),
        "plans": int(res.plan_ok.size),
    }
