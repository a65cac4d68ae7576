"""Faults of issue 6 items 2 and 3 on the plain-Python parts (no ROS): lost measurements
(plant losses, the estimator's open-loop prediction and the age of its estimate) and
solver failures (fallback plans, the time budget, the wave-off), with the graph's loops
against the reference simulator. The real graph is tested in test_graph_faults.py."""

import numpy as np
import pytest
from test_graph_loops import _Graph  # the four loops wired like the lockstep graph

from msgs_util import convert
from offline.reports.scenario_report import fly, named
from rompc_core.assembly import loop_parts, scenario_from_bundle
from rompc_core.faults import FaultyPlanner
from rompc_core.loops import EstimatorLoop, MPCLoop
from rompc_core.plant_loop import PlantLoop
from rompc_core.simulator import metrics
from rompc_core.waveoff import FALLBACK, NOMINAL, WAVEOFF, NoPlan, PlanSupervisor, WaveOff

SEED = 11


def _plant_loop(b, duration, **faults):
    q = loop_parts(b)
    sc = scenario_from_bundle(b, "A")
    kw = {"steps_per_solve": b.substeps, "noise": "uniform", "d_max": b.d_box, "v_max": b.v_box}
    return PlantLoop(q.plant, sc, duration, seed=SEED, **kw, **faults)


# ------------------------------------------------------------ lost measurements
def test_plant_loses_the_drawn_fraction_and_the_whole_blackout_and_keeps_d_and_v(bundle_level1):
    b = bundle_level1
    clean = _plant_loop(b, 40.0)
    lossy = _plant_loop(b, 40.0, drop_probability=0.2, blackout_start=10.0, blackout_duration=1.0)
    t = b.h * np.arange(lossy.n_steps)
    window = (t >= 10.0 - 1e-9) & (t < 11.0 - 1e-9)
    assert window.sum() == 100 and lossy.lost[window].all()
    # 3900 Bernoulli(0.2) draws outside the window: 4 standard deviations is 0.026
    outside = lossy.lost[~window].mean()
    assert abs(outside - 0.2) < 0.026, outside
    assert np.array_equal(lossy.v, clean.v) and np.array_equal(lossy.d, clean.d)
    again = _plant_loop(b, 40.0, drop_probability=0.2, blackout_start=10.0, blackout_duration=1.0)
    assert np.array_equal(again.lost, lossy.lost)  # seeded
    k = int(np.flatnonzero(lossy.lost)[0])
    for _ in range(k):
        lossy.advance(np.zeros(2))
    assert lossy.measurement() is None and lossy.dropped == 1
    with pytest.raises(ValueError, match="measurement_drop_probability must be in"):
        _plant_loop(b, 1.0, drop_probability=1.5)
    with pytest.raises(ValueError, match="duration >= 0"):
        _plant_loop(b, 1.0, blackout_duration=-1.0)


def test_lockstep_estimator_learns_of_a_lost_measurement_from_the_next_and_predicts(
    bundle_level1,
):
    """One reliable writer delivers in order: y_2 arriving before y_1 means y_1 was never
    sent; x_hat_2 is then the open-loop prediction (innovation zero), age 1."""
    b = bundle_level1
    sc = scenario_from_bundle(b, "A")
    est_core = loop_parts(b).estimator
    est = EstimatorLoop(est_core, sc.xhat0, b.rom_Cr, realtime=False)
    y, u = sc.xf0[:6] + 0.01, np.array([1.0, -0.5])
    out = est.add_measurement(0, y) + est.add_applied(0, u)
    assert [k for k, _ in out] == [0, 1] and est.age == 0
    x1 = out[-1][1]
    assert est.add_applied(1, u) == []  # waits for y_1
    out = est.add_measurement(2, y)  # y_1 lost
    assert [k for k, _ in out] == [2]
    np.testing.assert_array_equal(out[0][1], est_core.step(x1, u, b.rom_Cr @ x1))
    assert (est.age, est.age_of(2), est.lost, est.stale, est.max_age) == (1, 1, 1, 1, 1)
    out = est.add_applied(2, u)  # y_2 was there: fresh again
    assert [k for k, _ in out] == [3] and est.age_of(3) == 0 and est.age == 0


def test_realtime_estimator_ages_its_estimate_through_a_blackout(bundle_level1):
    b = bundle_level1
    sc = scenario_from_bundle(b, "A")
    est = EstimatorLoop(loop_parts(b).estimator, sc.xhat0, b.rom_Cr, realtime=True)
    y, u = sc.xf0[:6], np.zeros(2)
    est.add_measurement(0, y)
    ages = []
    for k in range(30):  # y_1 .. y_20 lost (plant publishes applied u_k at tick k + 1)
        out = est.add_applied(k, u)
        if not 1 <= k + 1 <= 20:
            out += est.add_measurement(k + 1, y)
        ages += [est.age_of(j) for j, _ in out]
        assert all(np.all(np.isfinite(x)) for _, x in out)
    assert est.lost == 20 and est.max_age == 20 and est.stale == 20
    assert ages[:22] == [0] + list(range(1, 21)) + [0], ages


def test_estimate_and_nominal_input_carry_age_and_mode_and_reject_bad_ones():
    x = np.arange(5.0)
    ns, back, age = convert.estimate_of(convert.estimate_msg(20_000_000, x, 7), 5)
    assert (ns, age) == (20_000_000, 7) and np.array_equal(back, x)
    ns, _, xbar, mode = convert.nominal_input_of(
        convert.nominal_input_msg(0, [1.0, 2.0], x, WAVEOFF), 2, 5
    )
    assert mode == WAVEOFF and np.array_equal(xbar, x)
    with pytest.raises(convert.ConversionError, match="estimate age must be an integer"):
        convert.estimate_msg(0, x, 1.5)
    with pytest.raises(convert.ConversionError, match=r"mpc mode must be an integer in \[0, 3\)"):
        convert.nominal_input_msg(0, [1.0, 2.0], x, 3)
    bad = convert.nominal_input_msg(0, [1.0, 2.0], x, 1)
    bad.data[-1] = 0.5
    with pytest.raises(convert.ConversionError, match="block 'mode' must be an integer"):
        convert.nominal_input_of(bad, 2, 5)


# -------------------------------------------------------------- solver failure
def test_go_around_is_a_qp_to_a_steady_climb_inside_the_tightened_go_around_set(bundle_level1):
    b = bundle_level1
    planner = loop_parts(b).planner
    wo = WaveOff.from_planner(planner, b.dt, climb_rate=2.0)
    d = planner.data
    step = d.A @ wo.x_c + d.B @ wo.u_c - wo.x_c
    want = np.zeros(d.n)
    want[1] = 2.0 * b.dt  # dp_z climbs 2 m/s * 0.05 s per MPC step, nothing else moves
    np.testing.assert_allclose(step, want, atol=1e-12)
    assert np.all(np.abs(wo.u_c) < b.u_tight)
    assert wo.x_c[4] == pytest.approx(2.0) and wo.x_c[3] == pytest.approx(0.0, abs=1e-12)
    # from the approach, the go-around QP converges to the climb and keeps the nominal
    # inside the tightened set (but for the climb above dp_z's box) all the way
    start = [10.0, -5.0, 0.0, 0.0, 0.0, 0.0]  # scenario A's: level, it must pitch up to climb
    x = np.zeros(d.n)
    x[:6] = start
    top = np.abs(x[:6])
    for j in range(1200):  # 60 s
        u0, x_plan, _ = wo.next_input(x, d.N)
        assert np.all(np.abs(u0) <= b.u_tight * (1 + 1e-9)) and x_plan.shape == (d.N + 1, d.n)
        x = d.A @ x + d.B @ u0
        top = np.maximum(top, np.abs(x[:6]))
    assert wo.qp_failures == 0 and 0.0 < wo.scale <= 1.0
    np.testing.assert_allclose(x[:6] - wo.reference(1200)[:6], 0.0, atol=0.05)
    others = [0, 2, 3, 4, 5]  # all but dp_z
    assert np.all(top[others] <= b.z_tight[others] * (1 + 1e-9)), (top, b.z_tight)
    assert x[1] > 100.0  # 2 m/s for 60 s, from -5 m
    # the clipped law the go-around replaces overshoots the pitch rate from the same start
    x = np.zeros(d.n)
    x[:6] = start
    wo2 = WaveOff.from_planner(planner, b.dt, climb_rate=2.0)
    wo2.p0 = x[[0, 1]].copy()
    clipped = 0.0
    for j in range(200):
        x = d.A @ x + d.B @ wo2.law(x, j)
        clipped = max(clipped, abs(x[5]))
    print(
        f"\npitch rate: go-around QP {np.degrees(top[5]):.2f}, clipped law {np.degrees(clipped):.2f} deg/s"
    )
    assert clipped > b.z_tight[5] > top[5]
    with pytest.raises(ValueError, match="outside the tightened input box"):
        WaveOff.from_planner(planner, b.dt, climb_rate=500.0)
    with pytest.raises(ValueError, match="climb_rate must be a positive number"):
        WaveOff.from_planner(planner, b.dt, climb_rate=-1.0)


class _Sol:
    def __init__(self, ok, status="", n=3, m=2):
        self.ok, self.status = ok, status
        self.u0, self.u_plan, self.x_plan = np.zeros(m), np.zeros((4, m)), np.zeros((5, n))


class _Law:
    def next_input(self, xbar, horizon):
        return np.ones(2), np.zeros((horizon + 1, 3)), np.zeros((horizon, 2))


def test_supervisor_falls_back_then_waves_off_for_good():
    shifted = []

    def shift(last):
        shifted.append(last)
        return _Sol(True, "shifted")

    sup = PlanSupervisor(shift, 4, _Law(), max_fallbacks=2)
    x = np.zeros(3)
    assert sup.decide(0, x, _Sol(True)).mode == NOMINAL
    modes = [sup.decide(5 * j, x, _Sol(False), "injected").mode for j in (1, 2, 3)]
    assert modes == [FALLBACK, FALLBACK, WAVEOFF] and sup.fallbacks == 2
    assert sup.waveoff_step == 15 and "2 fallback plans in a row" in sup.waveoff_reason
    assert sup.decide(20, x, _Sol(True)).mode == WAVEOFF  # latched
    # a fallback resets once a QP is good again
    sup = PlanSupervisor(shift, 4, _Law(), max_fallbacks=1)
    for ok in (True, False, True, False, True):
        assert sup.decide(0, x, _Sol(ok), None if ok else "x").mode in (NOMINAL, FALLBACK)
    # the first QP failing, or an infeasible shifted plan, waves off at once
    sup = PlanSupervisor(shift, 4, _Law())
    assert sup.decide(0, x, _Sol(False), "primal infeasible").mode == WAVEOFF
    assert sup.waveoff_reason == "first QP failed (primal infeasible)"
    sup = PlanSupervisor(lambda last: _Sol(False, "violates"), 4, _Law())
    sup.decide(0, x, _Sol(True))
    dec = sup.decide(5, x, _Sol(False), "f")
    assert dec.mode == WAVEOFF and "shifted plan is infeasible" in dec.status
    with pytest.raises(NoPlan):  # without a wave-off, as before
        PlanSupervisor(shift, 4).decide(0, x, _Sol(False), "f")


def test_a_qp_over_the_time_budget_is_replaced_by_the_shifted_plan(bundle_level1):
    b = bundle_level1
    q = loop_parts(b)
    sc = scenario_from_bundle(b, "A")
    planner = FaultyPlanner(q.planner, overruns=[2], delay=0.03)
    wo = WaveOff.from_planner(q.planner, b.dt)
    mpc = MPCLoop(planner, q.nominal, 0, b.substeps, waveoff=wo, time_budget=0.02)
    mpc.add_nominal_state(0, sc.xbar0)
    plans = [mpc.solve() for _ in range(4)]
    assert [p.mode for p in plans] == [NOMINAL, NOMINAL, FALLBACK, NOMINAL]
    assert mpc.overruns == 1 and mpc.failures == 0 and mpc.fallbacks == 1
    assert "over the time budget" in plans[2].status and plans[2].solve_seconds > 0.03


def _waveoff_graph(b, failures, max_fallbacks, duration):
    """The loops wired like the lockstep graph, the MPC with the node's wave-off."""
    q = loop_parts(b)
    graph = _Graph(b, "A", duration, "uniform")
    graph.mpc = MPCLoop(
        FaultyPlanner(q.planner, failures),
        graph.mpc.nominal,
        graph.n_pre,
        b.substeps,
        waveoff=WaveOff.from_planner(q.planner, b.dt),
        max_fallbacks=max_fallbacks,
    )
    return graph


@pytest.mark.parametrize(
    ("failures", "waveoff_j"),
    [(range(20, 200), 23), ([0], 0)],
    ids=["repeated-failures", "first-qp-fails"],
)
def test_loops_wave_off_exactly_like_simulate_and_climb_within_the_input_bounds(
    bundle_level1, failures, waveoff_j
):
    b = bundle_level1
    duration = 6.0

    def wrap(planner):
        return FaultyPlanner(planner, failures)

    ref = fly(b, "A", "uniform", duration, SEED, wrap_planner=wrap, waveoff=True, max_fallbacks=3)
    graph = _waveoff_graph(b, failures, 3, duration)
    xi = graph.run()
    assert np.array_equal(xi, ref.xi)
    kw = waveoff_j * b.substeps
    assert ref.waveoff_step == kw and graph.mpc.supervisor.waveoff_step == kw
    assert graph.mpc.mode == WAVEOFF
    assert list(ref.plan_mode[:waveoff_j]) == [NOMINAL] * min(waveoff_j, 20) + [FALLBACK] * (
        waveoff_j - min(waveoff_j, 20)
    )
    assert np.all(ref.plan_mode[waveoff_j:] == WAVEOFF)
    m = metrics(ref, constraints=named(np.concatenate([b.z_box, b.u_box])))
    t_wo = duration - kw * b.h
    print(
        f"\nwave-off at t = {kw * b.h:g} s: climbed {m['waveoff_climb_m']:.2f} m in {t_wo:g} s, "
        f"max |u| {np.abs(ref.u).max(axis=0)} (bounds {b.u_box}), margins {m['min_margin']}"
    )
    assert m["waved_off"] and not m["converged"]
    assert not m["violated"], m["min_margin"]  # inputs over the whole run
    assert np.all(np.abs(ref.u) <= b.u_box)
    # climbing away: dp_z rising at the end, by more than a third of the commanded rate
    # on average (the climb starts from the approach's sink, the law needs a few s)
    assert m["waveoff_climb_m"] > 2.0 * t_wo / 3.0
    assert ref.xi[-1, 4] > 1.0  # dp_z_dot, m/s


def test_monte_carlo_counts_a_run_that_waved_off_as_a_failed_approach(bundle_level1, monkeypatch):
    """A run whose first QP fails waves off: flown to the end on the go-around's
    constraints, no violation (inputs kept, the climb above the glideslope allowed), not
    in the ratios, and counted as a failed approach: the guarantee does not hold."""
    from offline.montecarlo import run as mc_run
    from offline.montecarlo.report import aggregate

    kw = {"base_seed": 0, "vertex_fraction": 0.0, "duration": 2.0, "spec_hash": "x" * 16}
    good = mc_run.run_one(bundle_level1, "A", 0, **kw)

    def first_qp_fails(*args, **kwargs):
        return fly(*args, wrap_planner=lambda p: FaultyPlanner(p, [0]), **kwargs)

    monkeypatch.setattr(mc_run, "fly", first_qp_fails)
    waved = mc_run.run_one(bundle_level1, "A", 1, **kw)
    res = waved["result"]
    assert "error" not in res and res["waved_off"] and res["waveoff_time"] == 0.0
    assert res["waveoff_reason"].startswith("first QP failed") and res["violations"] == []
    summary = aggregate([good, waved], bundle_level1)
    assert (summary["flown"], summary["waveoffs"], summary["violations"]) == (2, 1, 0)
    assert summary["first_qp_infeasible"] == 1
    assert summary["converged"] == int(good["result"]["converged"])  # the approach runs
    assert summary["all_runs_flown"] and not summary["guarantee_holds"]
    assert summary["failures"] == 1
    assert summary["failed_runs"] == [{"scenario": "A", "index": 1, "why": ["waveoff"]}]
    assert summary["waveoff_runs"][0]["index"] == 1
    assert summary["confidence"]["failures"] == 1


def test_a_waveoff_is_held_to_the_go_arounds_constraints():
    """After a wave-off the upper bound of dp_z no longer applies (the go-around climbs
    away on purpose); its lower bound and every other constraint still do."""
    from rompc_core.simulator import SimulationResult

    k = 40
    xi = np.zeros((k + 1, 6))
    xi[:, 1] = np.linspace(-9.0, 30.0, k + 1)  # climbs from 9 m below to 30 m above
    res = SimulationResult(
        dt=0.01, steps_per_solve=5, mpc_start=0, gain=np.zeros((2, 6)), t=0.01 * np.arange(k + 1),
        xi=xi, xhat=np.zeros((k + 1, 6)), xbar=np.zeros((k + 1, 6)), u=np.zeros((k, 2)),
        ubar=np.zeros((k, 2)), d=np.zeros((k, 3)), v=np.zeros((k, 6)),
        plan_k=np.arange(0, k, 5), x_plan=np.zeros((8, 2, 6)), u_plan=np.zeros((8, 1, 2)),
        plan_ok=np.zeros(8, bool), plan_status=[""] * 8, solve_seconds=np.zeros(8),
        wall_seconds=0.0, meta={"waveoff_step": 10},
    )  # fmt: skip
    cons = {"dp_z": 10.0, "dtheta": 0.1}
    m = metrics(res, constraints=cons)
    # before the wave-off (k <= 10, dp_z <= 0.75 m) and after it, only the floor counts
    assert m["waved_off"] and not m["violated"]
    assert m["min_margin"]["dp_z"] == pytest.approx(10.0 - 9.0)
    xi[12, 1] = -10.5  # below the floor after the wave-off: a violation
    assert metrics(res, constraints=cons)["violated"]
    res.meta["waveoff_step"] = None  # the same climb on the approach violates +10 m
    assert metrics(res, constraints=cons)["min_margin"]["dp_z"] == pytest.approx(-20.0)
