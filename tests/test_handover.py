"""Scenario B's hand-over to the MPC (docs/synthesis.md, "Scenario B's hand-over"):
the nominal state at t = 0 is the same for every disturbance and noise history, its
certificate holds, and a worst-case vertex history that made e3c08c1's hand-over
infeasible now starts the MPC feasibly and keeps the guarantee."""

import numpy as np
import pytest

from offline.reports.scenario_report import named
from offline.synthesis.handover import handover_certificate, pre_intercept_nominal
from rompc_core.assembly import loop_parts, scenario_from_bundle
from rompc_core.simulator import metrics, simulate
from rompc_core.waveoff import WaveOff

AFTER = 10.0  # s flown after the intercept


def _fly_b(b, disturbance, noise, duration=AFTER, rng=None):
    q = loop_parts(b)
    return simulate(
        q.plant, q.estimator, q.nominal, q.law, q.planner, scenario_from_bundle(b, "B"),
        duration, steps_per_solve=b.substeps, disturbance=disturbance, noise=noise,
        d_max=b.d_box, v_max=b.v_box, rng=rng, waveoff=WaveOff.from_planner(q.planner, b.dt),
    )  # fmt: skip


def _e3c08c1_handover(b, d: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The nominal state e3c08c1 handed over at t = 0, for the held d and v (a reference
    of the old behaviour, not used by the code): the plant flew the FOM's steady input
    u_B open loop for 50 s, the estimator and the nominal ROM started from the first
    measurement, x_hat = x_bar = [y_0; 0], and the nominal was driven by
    u_bar = u_B - K (x_hat - x_bar)."""
    q = loop_parts(b)
    sc = scenario_from_bundle(b, "B")
    q.plant.reset(sc.xf0.copy())
    u = np.asarray(b.scenario_b_u)
    xhat = xbar = None
    for _ in range(round(-sc.t_start / b.h)):
        y = q.plant.measure() + v
        if xhat is None:
            xhat = np.zeros(q.estimator.n)
            xhat[: y.size] = y
            xbar = xhat.copy()
        ubar = u - q.law.feedback(xhat, xbar)
        q.plant.advance(u, d)
        xhat = q.estimator.step(xhat, u, y)
        xbar = q.nominal.step(xbar, ubar)
    return xbar


def test_the_hand_over_state_does_not_depend_on_the_history_and_its_certificate_holds(
    bundle_level1,
):
    b = bundle_level1
    cert = handover_certificate(b)
    print(f"\nhand-over certificate: {cert}")
    assert cert.holds
    assert cert.first_qp_margin > 0.1 and cert.state_margin_t0 > 0.1
    assert cert.r_box_usage < 1.0
    # the FOM's and the ROM's steady states agree (static correction), x_hat = x_bar
    assert cert.initial_error_rigid < 1e-12 and cert.initial_error_fluid_rel < 1e-9
    traj, _ = pre_intercept_nominal(b)
    # intercept: dp = 0 at t = 0 up to the round-off of 5000 steps, the flight's velocity
    np.testing.assert_allclose(traj[-1, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(traj[-1, 3:5], traj[0, 3:5], rtol=1e-9)
    # two flights with other vertex histories: other plants, the very same x_bar(0)
    n_pre = traj.shape[0] - 1
    runs = [_fly_b(b, "vertices", "vertices", duration=b.dt, rng=seed) for seed in (1, 2)]
    assert not np.array_equal(runs[0].xi[n_pre], runs[1].xi[n_pre])
    for res in runs:
        np.testing.assert_array_equal(res.xbar[: n_pre + 1], traj)
        assert res.plan_ok[0]


@pytest.mark.parametrize("d_signs", [(1, 1, 1), (1, -1, 1)], ids=["d+++", "d+-+"])
def test_a_held_vertex_history_that_broke_e3c08c1s_hand_over_now_keeps_the_guarantee(
    bundle_level1, d_signs
):
    """d and v held at a vertex of their boxes for the whole flight (the worst kind of
    vertex sequence for a 50 s open-loop drift): e3c08c1's hand-over state drifted
    100-200 m and its first QP had no solution; now the first QP is feasible, nothing
    is violated, and every error stays below its bound at every substep."""
    b = bundle_level1
    d = np.asarray(d_signs, float) * b.d_box
    v = b.v_box.copy()
    old = _e3c08c1_handover(b, d, v)
    q = loop_parts(b)
    assert np.abs(old[:2]).max() > 50.0  # the drift of the open-loop pre-intercept flight
    assert not q.planner.solve(old).ok
    n = round(-scenario_from_bundle(b, "B").t_start / b.h) + round(AFTER / b.h)
    res = _fly_b(b, np.tile(d, (n, 1)), np.tile(v, (n, 1)))
    assert res.plan_ok[0] and res.waveoff_step is None, res.plan_status[0]
    m = metrics(
        res,
        constraints=named(np.concatenate([b.z_box, b.u_box])),
        bounds=named(b.error_bound),
        bounds_at="all",
    )
    ratio = max(m["max_abs_error_over_bound"].values())
    print(f"\n{d_signs}: old x_bar(0) dp = {old[:2]}; now max error / bound {ratio:.3f}")
    assert not m["violated"], m["min_margin"]
    assert 0.05 < ratio <= 1.0  # the held disturbance shows, and stays inside its bound
