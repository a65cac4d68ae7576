"""Run-time core (eqs. 12, 15, 16), the scenarios of paper V.C and the reference simulator.

The planner used here is a TEST PLANNER (:class:`LQRTestPlanner`): unconstrained
finite-horizon LQR by Riccati recursion with the same ``solve(x0)`` protocol and
fields as ``rompc_core.mpc.ROMPC``; it is not the ROMPC of eq. (14).  The
level-1 CFD model (``cfd_level1``) with a small rational Krylov fluid basis stands
in for the pipeline's balanced-truncation ROM, so that these checks stay fast.
"""

from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from offline.fom import assemble_fom, standard_form
from offline.rom import couple_rom
from offline.synthesis.gains import design_gains, estimator_gain, lqr
from rompc_core.control_law import ControlLaw
from rompc_core.draws import DISTURBANCE_BOX, NOISE_BOX, draw_box
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.nominal import NominalROM
from rompc_core.plant import BackwardEulerPlant
from rompc_core.scenarios import (
    Scenario,
    flight_from_meta,
    relative_velocity,
    scenario_a,
    scenario_b,
)
from rompc_core.simulator import PAPER_CONSTRAINTS, metrics, simulate
from rompc_core.sparse_lu import OrderedLU, grid_permutation
from rompc_core.systems import DescriptorSystem, zoh


@dataclass
class _TestSolution:
    u0: np.ndarray
    x_plan: np.ndarray
    u_plan: np.ndarray
    ok: bool = True
    status: str = "unconstrained LQR (test planner)"


class LQRTestPlanner:
    """TEST PLANNER: unconstrained finite-horizon LQR (backward Riccati recursion).

    Terminal weight: the discrete ARE solution, so the plan's first input is the
    infinite-horizon LQR input.  ``fail_at``: solve indices that report ``ok=False``
    with a NaN plan (to exercise the simulator's fallback).
    """

    def __init__(self, ad, bd, q, r, horizon: int = 20, fail_at: tuple[int, ...] = ()) -> None:
        p = sla.solve_discrete_are(ad, bd, q, r)
        gains = []
        for _ in range(horizon):
            k = -np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
            p = q + ad.T @ p @ (ad + bd @ k)
            p = 0.5 * (p + p.T)
            gains.append(k)
        self.gains = gains[::-1]
        self.ad, self.bd = ad, bd
        self.fail_at = set(fail_at)
        self.calls: list[np.ndarray] = []

    def solve(self, x0: np.ndarray) -> _TestSolution:
        self.calls.append(np.array(x0))
        xs, us = [np.asarray(x0, dtype=float)], []
        for k in self.gains:
            us.append(k @ xs[-1])
            xs.append(self.ad @ xs[-1] + self.bd @ us[-1])
        if len(self.calls) - 1 in self.fail_at:
            nan = np.full((len(us), us[0].size), np.nan)
            return _TestSolution(nan[0], np.array(xs) * np.nan, nan, ok=False, status="failed")
        return _TestSolution(us[0], np.array(xs), np.array(us))

    def shifted_plan(self, previous: _TestSolution) -> _TestSolution:
        """The previous plan one step on, its last input repeated (the fallback)."""
        u_plan = np.vstack([previous.u_plan[1:], previous.u_plan[-1:]])
        x_plan = np.vstack(
            [previous.x_plan[1:], self.ad @ previous.x_plan[-1] + self.bd @ u_plan[-1]]
        )
        return _TestSolution(u_plan[0].copy(), x_plan, u_plan, ok=True, status="shifted")


# ----------------------------------------------------------------- synthetic model
def _synthetic(seed: int = 0):
    """A 10-state FOM-shaped model (6 rigid-body states, 4 stable 'fluid' states).

    Rigid body: ``xi'' = -D xi' - S xi + F w + B0 u + d`` with zero position columns
    (like the CFD FOM); fluid: ``w' = -diag(2, 4, 7, 11) w + G [xi; xi']``.  The ROM
    is the model itself, so K, L come from the same design as the pipeline's.
    """
    rng = np.random.default_rng(seed)
    n = 10
    a = np.zeros((n, n))
    a[:3, 3:6] = np.eye(3)
    a[3:6, 2] = [0.0, 100.0, -30.0]
    a[3:6, 3:6] = -np.diag([0.3, 3.0, 5.0])
    a[3:6, 6:] = 0.1 * rng.standard_normal((3, 4))
    a[6:, 2:6] = 0.5 * rng.standard_normal((4, 4))
    a[6:, 6:] = -np.diag([2.0, 4.0, 7.0, 11.0])
    b = np.zeros((n, 2))
    b[3:6] = np.array([[-1.0, 0.0], [0.0, 0.0], [0.05, 1.0]]) / np.array([[40.0], [40.0], [5.0]])
    bw = np.zeros((n, 3))
    bw[3:6] = np.diag([1 / 40, 1 / 40, 1 / 5])
    c = np.hstack([np.eye(6), np.zeros((6, 4))])
    q = np.diag([10.0, 10.0, 1000.0, 100.0, 100.0, 100.0] + [1e-3] * 4)
    r = np.eye(2)
    k, _ = lqr(a, b, q, r)
    lgain = estimator_gain(a, c, bw, DISTURBANCE_BOX, NOISE_BOX)
    sys = DescriptorSystem(E=sp.eye(n), A=a, B=b, C=c, Bw=bw)
    return sys, a, b, c, k, lgain, q, r


def _loop(seed: int = 0, fail_at: tuple[int, ...] = ()):
    sys, a, b, c, k, lgain, q, r = _synthetic(seed)
    ad, bd = zoh(a, b, 0.05)
    return (
        BackwardEulerPlant(sys, 0.01),
        ReducedOrderEstimator(a, b, c, lgain),
        NominalROM(a, b),
        ControlLaw(k),
        LQRTestPlanner(ad, bd, q, r, fail_at=fail_at),
    )


# --------------------------------------------------------------------- level-1 CFD
@pytest.fixture(scope="module")
def level1(cfd_level1):
    m, mesh = cfd_level1.model, cfd_level1.mesh
    fom = assemble_fom(m)
    a, b, bw = standard_form(fom)
    inputs = -np.hstack([m.G0, m.C0])
    cols = [
        OrderedLU(m.H0 + s * sp.diags(m.A0), grid_permutation(mesh.ni, mesh.nj)).solve(inputs)
        for s in (0.0, 5.0, 30.0)
    ]
    v = np.linalg.qr(np.hstack(cols))[0]
    w = v @ np.linalg.inv(v.T @ (m.A0[:, None] * v)).T  # W^T A0 V = I
    rom = couple_rom(a, b, bw, fom.C, v, w, m.A0)
    gains = design_gains(rom, DISTURBANCE_BOX, NOISE_BOX)
    return {"model": m, "order": grid_permutation(mesh.ni, mesh.nj), "fom": fom, "a": a, "b": b, "rom": rom,
            "gains": gains}  # fmt: skip


# ------------------------------------------------------------------------- tests
def test_five_nominal_substeps_compose_exactly_to_the_0p05s_zoh_model():
    _, a, b, *_ = _synthetic()
    nominal = NominalROM(a, b, dt=0.01)
    ad, bd = zoh(a, b, 0.05)
    rng = np.random.default_rng(1)
    x0, u = rng.standard_normal(a.shape[0]), rng.standard_normal(2)
    x = x0
    for _ in range(5):
        x = nominal.step(x, u)
    # exp is a semigroup: the only difference is round-off in five products of
    # O(1) matrices (a few ulps times the norms), hence 1e-13 relative
    np.testing.assert_allclose(x, ad @ x0 + bd @ u, rtol=0, atol=1e-13 * np.abs(x).max())
    np.testing.assert_allclose(np.linalg.matrix_power(nominal.phi, 5), ad, atol=1e-13)


def test_intersample_maps_are_s_nominal_substeps_and_s_equal_5_is_the_mpc_model():
    _, a, b, *_ = _synthetic()
    nominal = NominalROM(a, b, dt=0.01)
    sub_a, sub_b = nominal.intersample_maps(5)
    assert sub_a.shape == (4, 10, 10) and sub_b.shape == (4, 10, 2)
    rng = np.random.default_rng(4)
    x0, u = rng.standard_normal(10), rng.standard_normal(2)
    x = x0
    for s in range(4):
        x = nominal.step(x, u)
        # the same products in another order: a few ulps of the O(1) terms
        np.testing.assert_allclose(sub_a[s] @ x0 + sub_b[s] @ u, x, rtol=0, atol=1e-14)
    ad, _ = zoh(a, b, 0.05)
    np.testing.assert_allclose(nominal.phi @ sub_a[3], ad, atol=1e-13)
    with pytest.raises(ValueError, match="nominal.substeps"):
        nominal.intersample_maps(0)


def test_estimator_with_exact_model_and_no_noise_converges_to_the_true_state():
    # True system = the estimator's model, at rest at an equilibrium with shifted
    # positions (scenario A: position does not enter the dynamics, u = 0).  Then y
    # is constant over each step, the ZOH of eq. (15) is exact and the error obeys
    # e+ = Phi_e e with Phi_e stable; the estimate starts at zero.
    _, a, b, c, _, lgain, _, _ = _synthetic()
    est = ReducedOrderEstimator(a, b, c, lgain, dt=0.01)
    assert np.max(np.abs(np.linalg.eigvals(est.phi))) < 1.0
    u = np.zeros(2)
    x_true = np.zeros(a.shape[0])
    x_true[:2] = 10.0, -5.0
    np.testing.assert_array_equal(a @ x_true, 0.0)
    xhat = np.zeros(a.shape[0])
    # slowest error mode about -0.4 1/s: 100 s shrink the 10 m initial error by
    # about exp(-40); 1e-9 m is well above round-off and far below the start
    for _ in range(10_000):
        xhat = est.step(xhat, u, c @ x_true)
    assert np.max(np.abs(xhat - x_true)) < 1e-9


def test_estimator_zoh_matches_integrating_eq15_with_held_inputs():
    _, a, b, c, _, lgain, _, _ = _synthetic()
    est = ReducedOrderEstimator(a, b, c, lgain, dt=0.01)
    rng = np.random.default_rng(3)
    x0, u, y = rng.standard_normal(10), rng.standard_normal(2), rng.standard_normal(6)
    f = lambda x: a @ x + b @ u + lgain @ (y - c @ x)
    x, h = x0.copy(), 0.01 / 200
    for _ in range(200):  # RK4, error O(h^4 |A-LC|^5) far below the tolerance
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(est.step(x0, u, y), x, rtol=1e-9, atol=1e-11)


def test_control_law_is_nominal_input_plus_feedback_on_the_estimate_error():
    law = ControlLaw(np.array([[1.0, 2.0, 0.0], [0.0, -1.0, 3.0]]))
    u = law.compute(np.array([5.0, -1.0]), np.array([1.0, 1.0, 1.0]), np.array([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(u, [5.0 + 1.0, -1.0 - 3.0])


def test_scenario_b_is_a_steady_state_of_the_fom_and_of_the_rom_moving_forward_and_up(level1):
    m, fom, a, b, rom = level1["model"], level1["fom"], level1["a"], level1["b"], level1["rom"]
    flight = flight_from_meta(m.meta)
    sc = scenario_b(fom, rom.Ar, rom.Br, order=level1["order"], **flight)
    vx, vz = sc.info["dp_x_dot"], sc.info["dp_z_dot"]
    # 5 m/s faster: moving forward, i.e. towards -x (x is aft); shallower: upwards
    assert vx < -4.0 and vz > 0.0
    assert (vx, vz) == pytest.approx(relative_velocity(35.0, np.radians(-2.0), **flight))
    assert relative_velocity(flight["v0"], flight["gamma0"], **flight) == pytest.approx((0, 0))
    # intercept at t = 0: dp(-50 s) = -50 s * dp_dot, for the plant and for the nominal
    np.testing.assert_allclose(sc.xf0[:2], [50.0 * -vx, 50.0 * -vz], rtol=1e-14)
    np.testing.assert_array_equal(sc.xbar0[:2], sc.xf0[:2])
    np.testing.assert_array_equal(sc.xhat0, sc.xbar0)
    u_b = np.asarray(sc.info["u_B"])
    x = sc.xf0.copy()
    x[:2] = 0.0
    xdot = np.zeros_like(x)
    xdot[:2] = vx, vz
    # standard form x' = A x + B u equals [xi_dot; 0; 0] to round-off (relative to
    # the size of the terms that cancel; the solve is a direct one)
    res = a @ x + b @ u_b - xdot
    scale = (abs(a) @ np.abs(x) + np.abs(b) @ np.abs(u_b)).max()
    assert np.abs(res).max() <= 1e-12 * scale
    assert sc.info["steady_state_rel_residual"] < 1e-12
    # the ROM's steady state of the same flight: x_r' = [dp_dot; 0], and the ROM's
    # static aerodynamics are the FOM's (static correction), so attitude and trim input
    # agree to round-off
    xr = sc.xbar0.copy()
    xr[:2] = 0.0
    np.testing.assert_allclose(rom.Ar @ xr + rom.Br @ sc.ubar_pre, np.r_[vx, vz, np.zeros(rom.n - 2)],
                               atol=1e-12 * np.abs(rom.Br @ sc.ubar_pre).max())  # fmt: skip
    np.testing.assert_allclose(sc.ubar_pre, u_b, rtol=1e-8)
    assert sc.xbar0[2] == pytest.approx(sc.xf0[2], rel=1e-8)
    # and the backward-Euler plant keeps flying it: positions advance by dt * dp_dot
    plant = BackwardEulerPlant(fom, 0.01, order=level1["order"])
    x1 = sc.xf0
    for _ in range(5):
        x1 = plant.step(x1, u_b)
    expect = sc.xf0.copy()
    expect[:2] += 0.05 * np.array([vx, vz])
    np.testing.assert_allclose(x1, expect, rtol=0, atol=1e-9 * np.abs(sc.xf0).max())


def test_scenario_a_with_the_test_planner_converges_on_the_level1_cfd_model(level1):
    rom, g, fom = level1["rom"], level1["gains"], level1["fom"]
    plant = BackwardEulerPlant(fom, 0.01, order=level1["order"])
    est = ReducedOrderEstimator(rom.Ar, rom.Br, rom.Cr, g.L)
    nominal = NominalROM(rom.Ar, rom.Br)
    planner = LQRTestPlanner(g.Ad, g.Bd, g.Q, g.R)
    sc = scenario_a(rom.n, fom.A.shape[0])
    res = simulate(plant, est, nominal, ControlLaw(g.K), planner, sc, 25.0)
    np.testing.assert_array_equal(res.xi[0], [10.0, -5.0, 0, 0, 0, 0])
    out = metrics(res, PAPER_CONSTRAINTS)
    assert out["converged"], out["final_rigid_state"]
    assert not out["violated"]
    assert res.plan_k.size == 25.0 / 0.05 and res.x_plan.shape == (500, 21, rom.n)
    # the UAV tracks the nominal: its rigid-body error stays well below the 10 m offset
    assert np.abs(res.rigid_error()).max() < 1.0


def test_simulator_is_deterministic_for_a_seed_and_streams_are_independent():
    kw = {"disturbance": "uniform", "noise": "uniform"}
    sc = scenario_a(10, 10)
    r1 = simulate(*_loop(), sc, 2.0, rng=7, **kw)
    r2 = simulate(*_loop(), sc, 2.0, rng=np.random.default_rng(7), **kw)
    for name in ("xi", "xhat", "xbar", "u", "ubar", "d", "v", "x_plan", "u_plan"):
        np.testing.assert_array_equal(getattr(r1, name), getattr(r2, name), err_msg=name)
    r3 = simulate(*_loop(), sc, 2.0, rng=8, **kw)
    assert not np.array_equal(r1.d, r3.d)
    # switching the noise off leaves the disturbance realisation unchanged
    r4 = simulate(*_loop(), sc, 2.0, rng=7, disturbance="uniform", noise="off")
    np.testing.assert_array_equal(r4.d, r1.d)
    assert not np.any(r4.v)
    assert np.all(np.abs(r1.d) <= DISTURBANCE_BOX) and np.all(np.abs(r1.v) <= NOISE_BOX)


def test_vertex_draws_are_plus_or_minus_the_bound():
    w = draw_box(np.random.default_rng(0), DISTURBANCE_BOX, 400, "vertices")
    np.testing.assert_array_equal(np.abs(w), np.broadcast_to(DISTURBANCE_BOX, w.shape))
    assert np.all((w > 0).mean(axis=0) > 0.4) and np.all((w > 0).mean(axis=0) < 0.6)


def test_substep_order_and_error_helpers_follow_the_reference_algebra():
    plant, est, nominal, law, planner = _loop()
    sc = scenario_a(10, 10)
    res = simulate(plant, est, nominal, law, planner, sc, 1.0, noise="uniform", rng=1)
    # the error is taken against the nominal ROM at the same substep (the tightening's)
    np.testing.assert_array_equal(res.rigid_error(), res.xi - res.xbar[:, :6])
    np.testing.assert_allclose(res.control_error_term(), res.u - res.ubar, atol=1e-12)
    # u_bar is the plan's first input, held for 5 substeps; x_bar follows eq. (12)
    np.testing.assert_array_equal(res.ubar[::5], res.u_plan[:, 0])
    assert np.all(res.ubar[1:5] == res.ubar[0])
    np.testing.assert_array_equal(res.xbar[1], nominal.step(res.xbar[0], res.ubar[0]))
    # the estimator saw the noisy measurement of the state before the plant step
    y0 = res.xi[0] + res.v[0]
    np.testing.assert_array_equal(res.xhat[1], est.step(res.xhat[0], res.u[0], y0))
    # x_bar after 5 substeps is the plan's second state (same ZOH model)
    np.testing.assert_allclose(res.xbar[5], res.x_plan[0, 1], atol=1e-12)


def test_pre_intercept_nominal_flies_its_own_input_and_eq16_flies_the_plant_along_it():
    """Before t = 0 the nominal ROM flies u_bar_pre open loop from x_bar0, whatever the
    draws, the plant gets eq. (16), and the MPC's first solve starts from that nominal."""
    plant, est, nominal, law, planner = _loop()
    xf0 = np.zeros(10)
    xf0[:6] = [30.0, -4.0, 0.01, -1.0, 0.2, 0.0]
    ubar_pre = np.array([20.0, -1.0])
    x0 = xf0.copy()
    sc = Scenario("B", xf0=xf0, n_rom=10, xhat0=x0, xbar0=x0, t_start=-1.0, ubar_pre=ubar_pre)
    res = simulate(plant, est, nominal, law, planner, sc, 1.0, noise="uniform",
                   disturbance="vertices", rng=2)  # fmt: skip
    assert res.mpc_start == 100 and res.t[100] == 0.0 and res.t[0] == -1.0
    np.testing.assert_array_equal(res.xhat[0], x0)
    expect = [x0]
    for _ in range(100):
        expect.append(nominal.step(expect[-1], ubar_pre))
    np.testing.assert_array_equal(res.xbar[:101], np.array(expect))
    np.testing.assert_array_equal(res.ubar[:100], np.broadcast_to(ubar_pre, (100, 2)))
    np.testing.assert_allclose(res.u[:100], ubar_pre + res.control_error_term()[:100], atol=1e-12)
    assert res.plan_k[0] == 100
    np.testing.assert_array_equal(planner.calls[0], res.xbar[100])
    # another draw: another plant history, the same hand-over state
    other = simulate(*_loop(), sc, 0.05, noise="uniform", disturbance="vertices", rng=3)
    assert not np.array_equal(other.xi[100], res.xi[100])
    np.testing.assert_array_equal(other.xbar[100], res.xbar[100])


def test_a_failed_solve_falls_back_to_the_shifted_previous_plan():
    plant, est, nominal, law, planner = _loop(fail_at=(2,))
    sc = scenario_a(10, 10)
    res = simulate(plant, est, nominal, law, planner, sc, 0.5)
    assert list(res.plan_ok[:4]) == [True, True, False, True]
    assert "failed" in res.plan_status[2]
    np.testing.assert_array_equal(res.ubar[10], res.u_plan[1, 1])
    assert np.all(np.isfinite(res.u))
    with pytest.raises(RuntimeError, match="substep 10"):
        simulate(*_loop(fail_at=(2,)), sc, 0.5, on_failure="raise")


def test_metrics_margins_and_error_ratios():
    res = simulate(*_loop(), scenario_a(10, 10), 1.0)
    out = metrics(res, PAPER_CONSTRAINTS, bounds={"dp_x": 2.0, "dT_c": 10.0}, bounds_at="all")
    assert out["min_margin"]["dp_x"] == pytest.approx(50.0 - 10.0)
    assert out["min_margin"]["dtheta_deg"] == pytest.approx(
        np.degrees(PAPER_CONSTRAINTS["dtheta"] - np.abs(res.xi[:, 2]).max())
    )
    assert out["min_margin"]["dT_c"] == pytest.approx(100.0 - np.abs(res.u[:, 0]).max())
    assert out["violated"] == any(v < 0.0 for v in out["min_margin"].values())
    assert not out["converged"]  # still about 10 m behind after 1 s
    ratios = {
        "dp_x": np.abs(res.rigid_error()[:, 0]).max() / 2.0,
        "dT_c": np.abs(res.control_error_term()[:, 0]).max() / 10.0,
    }
    assert out["max_abs_error_over_bound"] == pytest.approx(ratios, rel=1e-12)
    assert 0.0 < ratios["dT_c"]  # plant (backward Euler) and ROM (ZOH) differ slightly
    tight = metrics(res, {"dp_x": 5.0})
    assert tight["violated"] and set(tight["min_margin"]) == {"dp_x"}


def test_scenario_plot_is_written(tmp_path):
    from offline.reports.scenario_plots import plot_scenario

    plant, est, nominal, law, planner = _loop()
    x0 = np.r_[5.0, 0, 0, -1.0, 0, 0, np.zeros(4)]
    sc = Scenario("B", xf0=x0, n_rom=10, xhat0=x0, xbar0=x0, t_start=-0.5,
                  ubar_pre=np.array([1.0, 0.0]))  # fmt: skip
    res = simulate(plant, est, nominal, law, planner, sc, 0.5)
    path = plot_scenario(
        res, tmp_path / "b.png", PAPER_CONSTRAINTS, PAPER_CONSTRAINTS, plan_every=3
    )
    assert path.stat().st_size > 10_000


def test_validation_errors_name_the_field():
    _, a, b, c, k, lgain, *_ = _synthetic()
    with pytest.raises(ValueError, match="estimator.lgain"):
        ReducedOrderEstimator(a, b, c, lgain[:, :5])
    with pytest.raises(ValueError, match="estimator.dt"):
        ReducedOrderEstimator(a, b, c, lgain, dt=-1.0)
    est = ReducedOrderEstimator(a, b, c, lgain)
    with pytest.raises(ValueError, match="estimator.xhat"):
        est.step(np.zeros(9), np.zeros(2), np.zeros(6))
    with pytest.raises(ValueError, match="estimator.y has non-finite"):
        est.step(np.zeros(10), np.zeros(2), np.r_[np.nan, np.zeros(5)])
    with pytest.raises(ValueError, match="nominal.br"):
        NominalROM(a, b[:9])
    with pytest.raises(ValueError, match="nominal.ubar"):
        NominalROM(a, b).step(np.zeros(10), np.zeros(3))
    with pytest.raises(ValueError, match="control_law.xbar"):
        ControlLaw(k).compute(np.zeros(2), np.zeros(10), np.zeros(4))
    loop = _loop()
    sc = scenario_a(10, 10)
    with pytest.raises(ValueError, match="disturbance must be one of"):
        simulate(*loop, sc, 1.0, disturbance="gaussian", rng=0)
    with pytest.raises(ValueError, match="duration"):
        simulate(*loop, sc, 1.02)
    with pytest.raises(ValueError, match="rng"):
        simulate(*loop, sc, 1.0, noise="uniform")
    with pytest.raises(ValueError, match="scenario.n_rom"):
        simulate(*loop, scenario_a(8, 10), 1.0)
    with pytest.raises(ValueError, match="scenario.xf0"):
        simulate(*loop, scenario_a(10, 12), 1.0)
    with pytest.raises(ValueError, match="scenario.ubar_pre"):
        Scenario("B", xf0=np.zeros(10), n_rom=10, t_start=-1.0)
    res = simulate(*loop, sc, 0.05)
    with pytest.raises(ValueError, match="unknown key 'dp_y'"):
        metrics(res, {"dp_y": 1.0})
