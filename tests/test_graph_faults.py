"""Faults injected into the real graph (issue 6 items 2 and 3): lost measurements and a
blackout (realtime), QP failures and overruns with their fallback plans, and the
wave-off. Real rclpy nodes in one context on one executor, over DDS, like
test_graph_lockstep.py; the level-1 bundle of conftest.py.
"""

import os
import time

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

SEED = 7
EQUIVALENCE_TOL = 0.0  # as in test_graph_lockstep.py: one closed loop, exactly


def _domain_id(offset: int) -> int:
    return 1 + (os.getpid() + offset) % 100


@pytest.fixture(scope="module")
def bundle_path(bundle_level1_file):
    """The level-1 bundle as a file (conftest)."""
    return bundle_level1_file


class _Graph:
    """plant, estimator, mpc, controller and a listener of what they publish."""

    def __init__(self, bundle_path, domain_id, mode, plant=None, mpc=None, **common):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from std_msgs.msg import Float64MultiArray

        from fom_sim.plant_node import PlantNode
        from msgs_util import convert, diagnostics, qos, topics
        from uav_rompc.controller_node import ControllerNode
        from uav_rompc.estimator_node import EstimatorNode
        from uav_rompc.mpc_node import MPCNode

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        params = {"bundle_path": str(bundle_path), "mode": mode, "diagnostics_period": 0.25}
        params |= {"start_type_description_service": False, **common}

        def over(extra):
            return [Parameter(k, value=v) for k, v in {**params, **(extra or {})}.items()]

        kw = {"context": self.context, "start_parameter_services": False}
        self.plant = PlantNode(parameter_overrides=over(plant), **kw)
        self.estimator = EstimatorNode(parameter_overrides=over(None), **kw)
        self.mpc = MPCNode(parameter_overrides=over(mpc), **kw)
        self.controller = ControllerNode(parameter_overrides=over(None), **kw)
        self.nodes = [self.plant, self.estimator, self.mpc, self.controller]
        self.listener = rclpy.create_node("fault_listener", context=self.context)
        n, m = self.controller.n, self.controller.m
        self.truth, self.applied, self.commands = {}, {}, {}
        self.ages, self.modes, self.statuses = {}, {}, {}

        def keep(store, decode):
            return lambda msg: store.__setitem__(*decode(msg))

        def on_estimate(msg):
            ns, _, age = convert.estimate_of(msg, n)
            self.ages[ns] = age

        def on_input(msg):
            ns, _, _, mode = convert.nominal_input_of(msg, m, n)
            self.modes[ns] = mode

        def on_status(msg):
            for st in diagnostics.diagnostics_of(msg)[1]:
                self.statuses.setdefault(st.name, []).append(st)

        listen = qos.recorder_qos(mode)
        sub = self.listener.create_subscription
        sub(Odometry, topics.GROUND_TRUTH, keep(self.truth, convert.odometry_state), listen)
        sub(
            WrenchStamped,
            topics.APPLIED_COMMAND,
            keep(self.applied, convert.wrench_command),
            listen,
        )
        sub(WrenchStamped, topics.COMMAND, keep(self.commands, convert.wrench_command), listen)
        sub(Float64MultiArray, topics.ESTIMATE, on_estimate, listen)
        sub(Float64MultiArray, topics.NOMINAL_INPUT, on_input, listen)
        sub(DiagnosticArray, topics.DIAGNOSTICS, on_status, qos.DIAGNOSTICS)
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in [*self.nodes, self.listener]:
            self.executor.add_node(node)

    def fly(self, deadline_s: float) -> float:
        start = time.monotonic()
        while not self.plant.loop.done and time.monotonic() - start < deadline_s:
            self.executor.spin_once(timeout_sec=0.1)
        wall = time.monotonic() - start
        for node in self.nodes:
            node.publish_status()
        for _ in range(50):  # the last messages
            self.executor.spin_once(timeout_sec=0.01)
        return wall

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        for node in [*self.nodes, self.listener]:
            node.destroy_node()
        rclpy.shutdown(context=self.context)

    def series(self, store: dict, h_ns: int) -> tuple[np.ndarray, np.ndarray]:
        keys = sorted(store)
        return np.array(keys) // h_ns, np.array([store[k] for k in keys])

    def last(self, name: str) -> dict:
        return self.statuses[f"/{name}"][-1].values


def _flight(graph, b, waveoff_step=None):
    from offline.reports.graph_report import flight_metrics

    h_ns = round(b.h * 1e9)
    _, xi = graph.series(graph.truth, h_ns)
    _, applied = graph.series(graph.applied, h_ns)
    trim = graph.plant.cfg.trim
    return xi, applied - trim, flight_metrics(xi, applied - trim, b, 0, waveoff_step)


# Scenario A of the level-1 bundle enters the convergence ball for good at t = 17.9 s
# (test_graph_lockstep.py); 22 s leaves 3 s after a blackout early in the run.
REALTIME_SECONDS = 22.0
BLACKOUT = (3.0, 1.0)  # start, duration (s)


@pytest.mark.timeout(400)
def test_realtime_graph_with_lost_measurements_and_a_blackout_flags_stale_estimates_and_lands(
    bundle_level1, bundle_path
):
    """20 % of the measurements dropped, none for 1 s, and two QPs over their 20 ms time
    budget: the estimator predicts open loop and says how stale its estimate is, the MPC
    flies the shifted plans, scenario A converges within the original constraints."""
    b = bundle_level1
    graph = _Graph(
        bundle_path,
        _domain_id(80),
        "realtime",
        plant={
            "duration": REALTIME_SECONDS,
            "seed": SEED,
            "noise": "uniform",
            "disturbance": "uniform",
            "measurement_drop_probability": 0.2,
            "blackout_start": BLACKOUT[0],
            "blackout_duration": BLACKOUT[1],
        },
        mpc={"inject_qp_overruns": [150, 151], "inject_qp_delay": 0.03},
    )
    try:
        wall = graph.fly(deadline_s=REALTIME_SECONDS * 3 + 30)
        assert graph.plant.loop.done, f"plant at {graph.plant.loop.k} of {graph.plant.loop.n_steps}"
        lost = graph.plant.loop.lost.copy()
    finally:
        graph.close()
    h_ns = round(b.h * 1e9)
    k, ages = graph.series(graph.ages, h_ns)
    xi, u, out = _flight(graph, b)
    est, mpc, plant = graph.last("estimator"), graph.last("mpc"), graph.last("plant")
    k0, k1 = round(BLACKOUT[0] / b.h), round(sum(BLACKOUT) / b.h)
    print(
        f"\nrealtime A {REALTIME_SECONDS:g} s in {wall:.1f} s wall: {int(lost.sum())} of "
        f"{lost.size} measurements lost ({plant['dropped_measurements']} by the plant), "
        f"estimator lost {est['lost_measurements']}, stale {est['stale_estimates']}, max age "
        f"{est['max_age']}; plant deadline misses {plant['deadline_misses']}; mpc overruns "
        f"{mpc['qp_overruns']}, fallback plans {mpc['fallback_plans']}; converged "
        f"{out['converged']}, violated {out['violated']}, margins {out['min_margin']}"
    )
    # the plant really did not publish them
    assert lost[k0:k1].all() and abs(lost.mean() - (0.2 * 0.95 + 0.05)) < 0.03
    assert int(plant["dropped_measurements"]) == int(lost.sum())
    # the estimates of the blackout say how stale they are: age j after j substeps without
    # a measurement (realtime: the odd estimate may be lost on the way, best effort)
    inside = (k > k0) & (k <= k1)
    assert np.count_nonzero(inside) >= 90
    assert np.all(ages[inside] >= k[inside] - k0)
    assert int(est["max_age"]) >= 100 and int(est["stale_estimates"]) >= 100
    assert int(est["lost_measurements"]) >= 0.9 * lost.sum()
    assert np.all(ages[k > k1 + 20] <= 10)  # fresh again after the blackout
    # every status sent while stale says so
    stale = [st for st in graph.statuses["/estimator"] if int(st.values["age"]) > 0]
    assert all(st.level == 1 and "stale" in st.message for st in stale)
    # the overruns were replaced by the shifted plans
    # (a QP of the real solver over 20 ms would add one: 5 ms was the worst at load 8)
    overruns, fallbacks = int(mpc["qp_overruns"]), int(mpc["fallback_plans"])
    assert overruns >= 2 and fallbacks == overruns + int(mpc["failures"])
    assert mpc["flight_mode"] == "nominal" and set(graph.modes.values()) <= {0, 1}
    assert out["converged"], xi[-1]
    assert not out["violated"], out["min_margin"]
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= b.u_box)


LOCKSTEP_SECONDS = 25.0  # as test_graph_lockstep.py: 7 s of margin before the final window


def test_injected_qp_failures_fly_the_shifted_plans_and_the_run_still_lands(
    bundle_level1, bundle_path
):
    """Four failed QPs (three in a row): the MPC uses the shifted plans, says so (mode 1
    in nominal_input, ``fallback_plans`` on /diagnostics), and the lockstep flight is the
    reference simulator's with the same failures."""
    from offline.reports.scenario_report import fly
    from rompc_core.faults import FaultyPlanner

    b = bundle_level1
    failures = [10, 11, 12, 200]
    graph = _Graph(
        bundle_path,
        _domain_id(81),
        "lockstep",
        plant={
            "duration": LOCKSTEP_SECONDS,
            "seed": SEED,
            "noise": "uniform",
            "disturbance": "uniform",
        },
        mpc={"inject_qp_failures": failures},
    )
    try:
        wall = graph.fly(deadline_s=400.0)
        assert graph.plant.loop.done
    finally:
        graph.close()
    ref = fly(
        b,
        "A",
        "uniform",
        LOCKSTEP_SECONDS,
        SEED,
        wrap_planner=lambda p: FaultyPlanner(p, failures),
        waveoff=True,
    )
    xi, _, out = _flight(graph, b)
    diff = float(np.max(np.abs(xi - ref.xi)))
    mpc, ctl = graph.last("mpc"), graph.last("controller")
    print(
        f"\nlockstep A with QP failures at MPC steps {failures}: {wall:.1f} s wall, max |xi - "
        f"reference| {diff:.3g}, fallback plans {mpc['fallback_plans']}, margins "
        f"{out['min_margin']}"
    )
    assert xi.shape == ref.xi.shape and diff <= EQUIVALENCE_TOL
    h5 = round(b.h * 1e9) * b.substeps
    fallback = sorted(ns // h5 for ns, mode in graph.modes.items() if mode == 1)
    assert fallback == failures
    assert int(mpc["failures"]) == 4 and int(mpc["fallback_plans"]) == 4
    assert mpc["flight_mode"] == "nominal" and ctl["flight_mode"] == "nominal"
    assert out["converged"], xi[-1]
    assert not out["violated"], out["min_margin"]


@pytest.mark.parametrize(
    ("failures", "waveoff_j", "seconds"),
    [(list(range(20, 200)), 23, 5.0), ([0], 0, 4.0)],
    ids=["repeated-failures", "first-qp-fails"],
)
def test_wave_off_is_published_flown_within_the_input_bounds_and_climbs_away(
    bundle_level1, bundle_path, failures, waveoff_j, seconds
):
    """Three fallback plans in a row and a fourth failure, or the first QP failing (the
    node used to exit 3 there): the MPC waves off for good, both nodes say so, the
    controller flies eq. (16) around the climb-out nominal, every command is inside the
    original input bounds, the aircraft climbs; the flight is the reference's."""
    from offline.reports.scenario_report import fly
    from rompc_core.faults import FaultyPlanner

    b = bundle_level1
    graph = _Graph(
        bundle_path,
        _domain_id(82 + waveoff_j % 7),
        "lockstep",
        plant={"duration": seconds, "seed": SEED, "noise": "uniform", "disturbance": "uniform"},
        mpc={"inject_qp_failures": failures, "waveoff_after_fallbacks": 3},
    )
    try:
        graph.fly(deadline_s=200.0)
        assert graph.plant.loop.done
    finally:
        graph.close()
    ref = fly(
        b,
        "A",
        "uniform",
        seconds,
        SEED,
        wrap_planner=lambda p: FaultyPlanner(p, failures),
        waveoff=True,
        max_fallbacks=3,
    )
    kw = waveoff_j * b.substeps
    xi, u, out = _flight(graph, b, waveoff_step=kw)
    h5 = round(b.h * 1e9) * b.substeps
    modes = [graph.modes[ns] for ns in sorted(graph.modes)]
    mpc, ctl = graph.last("mpc"), graph.last("controller")
    climb = xi[-1, 1] - xi[kw, 1]
    print(
        f"\nwave-off at t = {kw * b.h:g} s ({mpc.get('waveoff_step')}): climbed {climb:.2f} m "
        f"in {seconds - kw * b.h:g} s, dp_z_dot {xi[-1, 4]:.2f} m/s, max |u| "
        f"{np.abs(u).max(axis=0)} of {b.u_box}; max |xi - reference| "
        f"{np.max(np.abs(xi - ref.xi)):.3g}"
    )
    assert sorted(graph.modes)[waveoff_j] // h5 == waveoff_j
    assert modes[:waveoff_j] == [0] * min(waveoff_j, 20) + [1] * max(waveoff_j - 20, 0)
    assert set(modes[waveoff_j:]) == {2} and len(modes) >= seconds / b.dt
    assert mpc["flight_mode"] == "waveoff" and int(mpc["waveoff_step"]) == kw
    assert ctl["flight_mode"] == "waveoff"
    assert graph.statuses["/controller"][-1].level == 1
    assert "wave-off" in graph.statuses["/mpc"][-1].message
    # eq. (16) around the climb-out nominal: the reference's flight, inputs in the box
    assert float(np.max(np.abs(xi - ref.xi))) <= EQUIVALENCE_TOL
    _, commands = graph.series(graph.commands, round(b.h * 1e9))
    cmd = commands - graph.plant.cfg.trim
    assert np.all(np.isfinite(cmd)) and np.all(np.abs(cmd) <= b.u_box)
    assert out["waved_off"] and not out["violated"], out["min_margin"]
    assert climb > 0.5 * 2.0 * (seconds - kw * b.h) - 1.0 and xi[-1, 4] > 0.5


def test_run_graph_flies_injected_faults_and_the_report_shows_the_wave_off(
    bundle_level1, bundle_path, tmp_path
):
    """``run_graph.sh --params FILE`` hands the fault parameters to every node; the first
    QP fails, the recorded run waves off, and the graph report says so instead of
    calling it a violation."""
    import subprocess
    from pathlib import Path

    from offline.reports.graph_report import graph_section

    root = Path(__file__).resolve().parents[1]
    faults = tmp_path / "faults.yaml"
    faults.write_text("/**:\n  ros__parameters:\n    inject_qp_failures: [0]\n")
    env = dict(os.environ, ROS_DOMAIN_ID=str(_domain_id(90)))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    args = ["--bundle", str(bundle_path), "--duration", "2", "--out", str(tmp_path)]
    proc = subprocess.run(
        [
            "bash",
            str(root / "scripts/run_graph.sh"),
            *args,
            "--compose",
            "all",
            "--params",
            str(faults),
        ],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    bag = tmp_path / "graph_A_lockstep"
    section, md, _ = graph_section(bag, bundle_path, "A", 2.0, 0, "off")
    print(f"\nrecorded wave-off: {md.splitlines()[6]}")
    assert section["waved_off"] and section["waveoff_time"] == 0.0
    assert not section["violated"] and not section["converged"]
    assert section["waveoff_climb_m"] > 2.0
    assert "**Waved off** at t = 0.00 s" in md
    mpc = section["node_status"]["/mpc"]
    assert mpc["flight_mode"] == "waveoff" and mpc["waveoff_step"] == "0"
    assert section["node_status"]["/controller"]["flight_mode"] == "waveoff"
    log = (bag / "logs" / "container.log").read_text()
    assert "WAVE-OFF" in log and "Traceback" not in log


@pytest.mark.parametrize(
    ("node", "params", "message"),
    [
        ("plant", {"measurement_drop_probability": 0.2}, "need mode 'realtime'"),
        ("plant", {"mode": "realtime", "blackout_duration": -1.0}, "duration >= 0"),
        ("mpc", {"inject_qp_failures": [3, -1]}, "'inject_qp_failures' must be a list"),
        ("mpc", {"waveoff_climb_rate": 400.0}, "outside the tightened input box"),
        ("mpc", {"waveoff_climb_rate": -1.0}, "climb_rate must be a positive number"),
    ],
    ids=["lockstep-drops", "negative-blackout", "negative-step", "impossible-climb", "descent"],
)
def test_bad_fault_parameters_stop_the_node_naming_them(bundle_path, node, params, message):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from fom_sim.plant_node import PlantNode
    from uav_rompc.mpc_node import MPCNode

    context = Context()
    rclpy.init(context=context, domain_id=_domain_id(95))
    over = [Parameter(k, value=v) for k, v in {"bundle_path": str(bundle_path), **params}.items()]
    try:
        with pytest.raises(ValueError, match=message):
            {"plant": PlantNode, "mpc": MPCNode}[node](context=context, parameter_overrides=over)
    finally:
        rclpy.shutdown(context=context)
