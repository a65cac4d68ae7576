"""A closed-loop scenario of a generic LTI plant, flown by the reference simulator.

The plant starts at the steady state of a constant input ``u_s`` (the spec's
``scenario.steady_input``: ``A x_0 + B u_s = 0``), the estimator and the nominal ROM at
the ROM's (``A_r x + B_r u_s = 0`` in the stage's coordinates), and the ROMPC (eq. 14)
with the tightened sets and terminal set of :mod:`offline.lti.stage` brings it to the
origin. The loop is :func:`rompc_core.simulator.simulate`, the one the UAV's reference
runs and the nodes use (:class:`rompc_core.plant.BackwardEulerPlant`,
:class:`~rompc_core.estimator.ReducedOrderEstimator`, :class:`~rompc_core.mpc.ROMPC`,
:class:`~rompc_core.control_law.ControlLaw`). The report checks what the guarantee
says: the constraints hold, every error stays below its bound at every substep, the
nominal plans stay in the tightened sets.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.lti.spec import LTISpec, SpecError
from offline.lti.stage import LTIStage
from rompc_core.control_law import ControlLaw
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.mpc import ROMPC, MPCData
from rompc_core.nominal import NominalROM
from rompc_core.plant import BackwardEulerPlant
from rompc_core.scenarios import Scenario
from rompc_core.simulator import SimulationResult, simulate


def steady_start(stage: LTIStage, u_s: np.ndarray) -> Scenario:
    """The plant and the ROM at rest under ``u_s`` (module docstring)."""
    fom = stage.fom
    x0 = spla.splu(sp.csc_matrix(fom.A)).solve(-(fom.B @ u_s))
    xr0 = np.linalg.solve(stage.a, -(stage.b @ u_s))
    return Scenario(
        name="steady_input", xf0=x0, n_rom=stage.n, xhat0=xr0, xbar0=xr0.copy(),
        info={"steady_input": [float(v) for v in u_s]},
    )  # fmt: skip


def fly_lti(
    stage: LTIStage,
    spec: LTISpec,
    *,
    disturbance: str = "uniform",
    noise: str = "uniform",
    seed: int = 0,
) -> SimulationResult:
    """The scenario of the module docstring for ``spec.duration`` seconds."""
    if spec.steady_input is None:
        raise SpecError("spec: scenario.steady_input is needed to fly the plant")
    h = spec.dt / spec.substeps
    sub_a, sub_b = NominalROM(stage.a, stage.b, dt=h).intersample_maps(spec.substeps)
    term = stage.terminal
    data = MPCData(
        A=stage.Ad, B=stage.Bd, Q=stage.Q, R=stage.R, P=term.P, N=spec.horizon,
        hx=stage.hx, hx_rhs=stage.hx_rhs, hu=stage.hu, hu_rhs=stage.hu_rhs,
        Gf=term.terminal_set.G, gf=term.terminal_set.g, K_t=term.K_t,
        sub_A=sub_a, sub_B=sub_b,
    )  # fmt: skip
    return simulate(
        BackwardEulerPlant(stage.fom, h),
        ReducedOrderEstimator(stage.a, stage.b, stage.c, stage.L, dt=h, dr=stage.d),
        NominalROM(stage.a, stage.b, dt=h),
        ControlLaw(stage.K),
        ROMPC(data),
        steady_start(stage, np.asarray(spec.steady_input)),
        spec.duration,
        steps_per_solve=spec.substeps,
        disturbance=disturbance,
        noise=noise,
        d_max=np.asarray(spec.disturbance_box),
        v_max=np.asarray(spec.noise_box),
        rng=seed,
        on_failure="raise",
    )


def scenario_figures(stage: LTIStage, spec: LTISpec, res: SimulationResult) -> dict:
    """What the guarantee says, measured on ``res``: the largest |output| and |input|
    over their constraints, every error over its bound (all substeps), the nominal
    plans' largest violation of the tightened rows, and the final outputs."""
    rows = list(spec.constrained)
    t = stage.tightening
    nz = len(rows)
    fom = stage.fom
    # the plant's C x_k from its measurement C x_k + D u_{k-1} + Dw d_{k-1}; the
    # constrained output just after command k, C x_k + D u_k + Dw d_k (k < K)
    u_prev = np.vstack([np.zeros((1, res.u.shape[1])), res.u[:-1]])
    d_prev = np.vstack([np.zeros((1, res.d.shape[1])), res.d[:-1]])
    cx = res.xi[:-1] - u_prev @ fom.D.T - d_prev @ fom.Dw.T
    z = (cx + res.u @ fom.D.T + res.d @ fom.Dw.T)[:, rows]
    zbar = res.xbar[:-1] @ stage.c[rows].T + res.ubar @ stage.d[rows].T
    error = z - zbar
    u_err = res.control_error_term()
    plan_viol = 0.0
    for x_plan, u_plan in zip(res.x_plan, res.u_plan, strict=True):
        plan_viol = max(
            plan_viol,
            float((x_plan[1:] @ stage.hx.T - stage.hx_rhs).max(initial=0.0)),
            float((u_plan @ stage.hu.T - stage.hu_rhs).max(initial=0.0)),
        )
    return {
        "max_abs_output_over_constraint": {
            t.names[i]: float(np.abs(z[:, i]).max() / t.original[i]) for i in range(nz)
        },
        "max_abs_input_over_constraint": {
            t.names[nz + j]: float(np.abs(res.u[:, j]).max() / t.original[nz + j])
            for j in range(res.u.shape[1])
        },
        "max_abs_error_over_bound": {
            **{t.names[i]: float(np.abs(error[:, i]).max() / t.difference[i]) for i in range(nz)},
            **{
                t.names[nz + j]: float(np.abs(u_err[:, j]).max() / t.difference[nz + j])
                for j in range(res.u.shape[1])
            },
        },
        "nominal_plan_max_violation_of_tightened": plan_viol,
        "final_outputs": [float(v) for v in res.xi[-1]],
        "plans_ok": int(np.count_nonzero(res.plan_ok)),
        "plans": int(res.plan_ok.size),
    }
