"""Scenario B's hand-over to the MPC, proven for every disturbance and noise history.

Paper IV.C-E, V.C.2; the derivation is in docs/synthesis.md, "Scenario B's hand-over".
The guarantee of the tightened sets needs, at the intercept ``t = 0``:

* **(P1)** the first QP of eq. (14), from the nominal state ``x_bar(0)``, is feasible
  (recursive feasibility then keeps every later QP feasible, paper IV.C), and
  ``x_bar(0)`` itself lies in the tightened state set (eq. 14 constrains the states
  from ``i = 1`` on);
* **(P2)** the nominal sequence ``r_t = (x_bar_t, u_bar_t)`` that the error bounds'
  window of ``tau`` MPC steps sees before ``t = 0`` obeys the assumptions of the r-part
  LPs (:mod:`offline.synthesis.tightening`): ROM dynamics, ``|C^r x_bar| <= z`` with the
  positions relaxed, ``|u_bar| <= u_max``, the fluid states in their box;
* **(P3)** the error ``(x^f - V x_bar, x_hat - x_bar)`` is zero where the loop starts.

With the hand-over of :mod:`rompc_core.scenarios` the nominal ROM flies the ROM's
steady state of the pre-intercept flight open loop, ``x_bar_{k+1} = Phi_h x_bar_k +
Gamma_h u_bar_B`` from ``x_bar_B``: no measurement enters it, so ``x_bar(0)`` and the
whole pre-intercept ``r`` are the same for every ``d``, ``v`` history, and P1-P3 are
facts about one deterministic trajectory, checked here once:

* P1 by a linear program over the QP's own rows (``ROMPC.constraint_rows``):
  ``max s`` over input sequences ``U`` with ``g_i U + s b_i <= w_i(x_bar(0))`` (``b_i``
  the row's bound at ``x = 0``).  The margin reported is ``min_i (w_i - g_i U*) / b_i``
  re-evaluated in numpy for the LP's ``U*``: positive means ``U*`` is a feasible plan
  that keeps every row that fraction of its bound away; the worst disturbance and noise
  history cannot change it, since ``x_bar(0)`` does not depend on them.
* P2 by evaluating the pre-intercept nominal, on the MPC grid, against the LP box.
* P3: the FOM's and the ROM's steady states of the same flight; their difference
  ``x^f(-lead) - V x_bar_B`` is reported (round-off with the static correction, exactly
  zero in exact arithmetic), and ``x_hat`` starts at ``x_bar``.

The same steady flight leaves a first term in the error bounds of the windows that start
in it (the free response of its non-position state): :func:`steady_flight_first_term`
computes it for the controller stage, which adds it to the bounds.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import linprog

from offline.synthesis.tightening import r_part_box
from rompc_core.assembly import mpc_data, scenario_from_bundle
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.mpc import ROMPC, MPCSolution
from rompc_core.nominal import NominalROM
from rompc_core.scenarios import Scenario
from rompc_core.simulator import simulate
from rompc_core.vehicle import N_RIGID


@dataclass
class HandoverCertificate:
    """P1-P3 of the module docstring for one bundle's scenario B."""

    holds: bool  # P1 and P2 hold (margins > 0) and P3 is round-off
    xbar0: list[float]  # x_bar at t = 0 (the MPC's first state), rigid-body part
    first_qp_margin: float  # P1: min relative slack of the QP's rows at the LP's plan
    first_qp_tightest: str  # which group of rows holds the minimum
    state_margin_t0: float  # P1: min (z_tight - |x_bar(0)|) / z_tight
    r_box_usage: float  # P2: max |r_t| / r_box over the pre-intercept MPC grid (< 1)
    r_box_usage_name: str  # its component
    initial_error_rigid: float  # P3: max |xi^f - xi_bar| at t = -lead
    initial_error_fluid_rel: float  # P3: max |w - V x_bar fluid| / max |w|
    ubar_minus_u_fom: float  # max |u_bar_B - u_B| (ROM against FOM steady input)
    lead_seconds: float

    def as_dict(self) -> dict:
        return asdict(self)


class RestPlanner:
    """The nominal held at rest, ``x_bar = 0``, ``u_bar = 0`` (the planner protocol of
    :func:`rompc_core.simulator.simulate`): the loop then flies its free response."""

    def __init__(self, n: int, m: int) -> None:
        self.n, self.m = n, m

    def solve(self, x0: np.ndarray) -> MPCSolution:
        zero_u, zero_x = np.zeros((1, self.m)), np.zeros((2, self.n))
        return MPCSolution(zero_u[0], zero_x, zero_u, True, "nominal at rest", 0, 0.0, 0.0, 0.0)

    def shifted_plan(self, previous: MPCSolution) -> MPCSolution:
        """Rest shifted by one step is rest."""
        return previous


def steady_flight_first_term(
    plant, estimator, nominal, law, xf0: np.ndarray, xbar0: np.ndarray, tau: int, substeps: int
) -> np.ndarray:
    """The first term of DESIGN §5 for an error-bound window that starts on a steady
    flight (:mod:`offline.synthesis.tightening`): the loop in that flight's equilibrium
    (plant at ``xf0``, ``x_hat = x_bar0``, error zero), positions shifted to zero
    (translation invariance), then the nominal at rest; the 8 outputs (rigid-body error,
    ``K d``) after ``tau`` MPC steps at each substep offset, ``(8, substeps)``, by the
    reference simulator on the loop's own parts."""
    xf0, xbar0 = np.array(xf0, dtype=float), np.array(xbar0, dtype=float)
    xf0[:2] = xbar0[:2] = 0.0
    sc = Scenario("first term", xf0=xf0, n_rom=xbar0.size, xhat0=xbar0, xbar0=np.zeros_like(xbar0))
    res = simulate(
        plant, estimator, nominal, law, RestPlanner(nominal.n, nominal.m), sc,
        tau * substeps * estimator.dt, steps_per_solve=substeps,
    )  # fmt: skip
    k = np.arange((tau - 1) * substeps, tau * substeps)
    return np.hstack([res.rigid_error()[k], res.control_error_term()[k]]).T


def pre_intercept_nominal(b: ControllerBundle) -> tuple[np.ndarray, np.ndarray]:
    """``(x_bar at every substep from t = -lead to 0, u_bar_B)``: the nominal ROM of
    scenario B before the intercept, by the very :class:`NominalROM` the loop steps."""
    sc = scenario_from_bundle(b, "B")
    nominal = NominalROM(b.rom_Ar, b.rom_Br, dt=b.h)
    n_pre = round(-sc.t_start / b.h)
    traj = np.empty((n_pre + 1, nominal.n))
    traj[0] = sc.xbar0
    for k in range(n_pre):
        traj[k + 1] = nominal.step(traj[k], sc.ubar_pre)
    return traj, sc.ubar_pre


def first_qp_margin(planner: ROMPC, x0: np.ndarray) -> tuple[float, str, np.ndarray]:
    """P1: ``(margin, tightest row group, U*)`` of the LP of the module docstring."""
    g, w, bound = planner.constraint_rows(x0)
    nu = g.shape[1]
    # variables (U, s): max s  s.t.  g U + s bound <= w,  s <= 1
    res = linprog(
        c=np.r_[np.zeros(nu), -1.0],
        A_ub=np.hstack([g, bound[:, None]]),
        b_ub=w,
        bounds=[(None, None)] * nu + [(None, 1.0)],
        method="highs",
    )
    if res.status != 0 or res.x is None:
        return -np.inf, f"LP: {res.message}", np.full(nu, np.nan)
    u = res.x[:nu]
    slack = (w - g @ u) / bound  # re-evaluated: the certificate is this, not the LP's s
    i = int(np.argmin(slack))
    return float(slack[i]), planner.row_group(i), u


def handover_certificate(b: ControllerBundle) -> HandoverCertificate:
    """P1-P3 (module docstring) for scenario B on bundle ``b``."""
    traj, ubar = pre_intercept_nominal(b)
    sc = scenario_from_bundle(b, "B")
    x0 = traj[-1]
    planner = ROMPC(mpc_data(b))
    margin, group, _ = first_qp_margin(planner, x0)
    z_tight = np.asarray(b.z_tight)
    state_t0 = float(np.min((z_tight - np.abs(x0[:N_RIGID])) / z_tight))
    # the nominal box the error bounds hold over (offline.synthesis.nominal_box)
    box = np.asarray(b.meta["r_part_box"], dtype=float)
    _, r_box = r_part_box(b.mpc_A, b.mpc_B, box[:N_RIGID], box[N_RIGID:])
    grid = traj[:: b.substeps]
    r = np.hstack([grid, np.broadcast_to(ubar, (grid.shape[0], ubar.size))])
    usage = np.abs(r) / r_box
    j = int(np.argmax(usage.max(axis=0)))
    names = list(b.meta["state_names"]) + list(b.meta["input_names"])
    xf0 = np.asarray(b.scenario_b_x0)
    lifted = np.asarray(b.V_cfd) @ sc.xbar0[N_RIGID:] + np.asarray(b.T_cfd) @ sc.xbar0[:N_RIGID]
    w0 = xf0[N_RIGID:]
    e_rigid = float(np.max(np.abs(xf0[:N_RIGID] - sc.xbar0[:N_RIGID])))
    e_fluid = float(np.max(np.abs(w0 - lifted)) / max(float(np.max(np.abs(w0))), 1e-300))
    holds = bool(
        margin > 0.0
        and state_t0 > 0.0
        and usage.max() < 1.0
        and e_rigid <= 1e-9 * max(1.0, float(np.max(np.abs(xf0[:N_RIGID]))))
        and e_fluid <= 1e-9
        and np.array_equal(sc.xhat0, sc.xbar0)
    )
    return HandoverCertificate(
        holds=holds,
        xbar0=[float(v) for v in x0[:N_RIGID]],
        first_qp_margin=margin,
        first_qp_tightest=group,
        state_margin_t0=state_t0,
        r_box_usage=float(usage.max()),
        r_box_usage_name=names[j],
        initial_error_rigid=e_rigid,
        initial_error_fluid_rel=e_fluid,
        ubar_minus_u_fom=float(np.max(np.abs(ubar - np.asarray(b.scenario_b_u)))),
        lead_seconds=float(-sc.t_start),
    )
