"""The node graph over real DDS: lockstep equivalence with the simulator, start and stop.

Launch-free: the nodes are created by the tests, in this process on one
SingleThreadedExecutor, or as separate processes from their console entry points.
Every test has its own ROS domain (derived from the process id, like
test_ros_smoke.py) and keeps DDS on the loopback interface.

The level-1 bundle of conftest.py (ROM n = 14) keeps this quick; the claim is
about the plumbing, which does not depend on the model size.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[1]
GRAPH_YAML = ROOT / "ros_ws/src/uav_rompc/config/graph.yaml"
PLANT_YAML = ROOT / "ros_ws/src/fom_sim/config/plant.yaml"
BIN = Path(sys.executable).parent
NODES = ("plant", "estimator", "mpc", "controller")
SEED = 7
# One closed loop: the reference simulator composes the nodes' loops and sends the
# command as trim + u, as the controller does, so the lockstep graph reproduces it exactly.
EQUIVALENCE_TOL = 0.0


def _domain_id(offset: int) -> int:
    return 1 + (os.getpid() + offset) % 100


@pytest.fixture(scope="module")
def bundle_path(bundle_level1_file):
    """The level-1 bundle as a file (conftest)."""
    return bundle_level1_file


class _InProcessGraph:
    """plant, estimator, mpc, controller and a ground-truth listener in one context."""

    def __init__(self, bundle_path, domain_id, scenario="A", mode="lockstep", **plant_parameters):
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from fom_sim.plant_node import PlantNode
        from msgs_util import convert, qos, topics
        from uav_rompc.controller_node import ControllerNode
        from uav_rompc.estimator_node import EstimatorNode
        from uav_rompc.mpc_node import MPCNode

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        common = [
            Parameter("bundle_path", value=str(bundle_path)),
            Parameter("scenario", value=scenario),
            Parameter("mode", value=mode),
            Parameter("start_type_description_service", value=False),
        ]
        plant = [Parameter(k, value=v) for k, v in plant_parameters.items()]
        # no parameter services: fewer entities in the one wait set, a faster executor
        kwargs = {"context": self.context, "start_parameter_services": False}
        self.plant = PlantNode(parameter_overrides=common + plant, **kwargs)
        self.nodes = [
            self.plant,
            EstimatorNode(parameter_overrides=common, **kwargs),
            MPCNode(parameter_overrides=common, **kwargs),
            ControllerNode(parameter_overrides=common, **kwargs),
        ]
        self.listener = rclpy.create_node("truth_listener", context=self.context)
        self.truth: dict[int, np.ndarray] = {}

        def on_truth(msg):
            ns, xi = convert.odometry_state(msg)
            self.truth[ns] = xi

        listen = qos.recorder_qos(mode)  # matches the writers of either mode
        self.listener.create_subscription(Odometry, topics.GROUND_TRUTH, on_truth, listen)
        self.applied: dict[int, np.ndarray] = {}

        def on_applied(msg):
            ns, tau = convert.wrench_command(msg)
            self.applied[ns] = tau

        self.listener.create_subscription(WrenchStamped, topics.APPLIED_COMMAND, on_applied, listen)
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in [*self.nodes, self.listener]:
            self.executor.add_node(node)

    def spin_until_done(self, deadline_s: float) -> float:
        start = time.monotonic()
        while not self.plant.loop.done and time.monotonic() - start < deadline_s:
            self.executor.spin_once(timeout_sec=0.1)
        wall = time.monotonic() - start
        for _ in range(50):  # let the last ground truth arrive
            self.executor.spin_once(timeout_sec=0.01)
        return wall

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        for node in [*self.nodes, self.listener]:
            node.destroy_node()
        rclpy.shutdown(context=self.context)


def _diagnostics_listener(context, statuses):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from msgs_util import diagnostics, qos, topics

    def on_diagnostics(msg):
        for st in diagnostics.diagnostics_of(msg)[1]:
            statuses.setdefault(st.name, []).append(st)

    node = rclpy.create_node("diagnostics_listener", context=context)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, qos.DIAGNOSTICS)
    return node


def test_realtime_plant_alone_holds_the_trim_command_and_counts_every_missed_deadline(
    bundle_path,
):
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from fom_sim.plant_node import PlantNode
    from msgs_util import convert, diagnostics, qos, topics

    context = Context()
    rclpy.init(context=context, domain_id=_domain_id(60))
    params = {"bundle_path": str(bundle_path), "mode": "realtime", "duration": 0.5}
    params.update(wait_for_graph=False, diagnostics_period=0.2)
    plant = PlantNode(
        context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    applied = []
    statuses: dict = {}
    listener = _diagnostics_listener(context, statuses)
    listener.create_subscription(
        WrenchStamped,
        topics.APPLIED_COMMAND,
        lambda msg: applied.append(convert.wrench_command(msg)[1]),
        qos.recorder_qos("realtime"),  # best effort, like the realtime writer
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(plant)
    executor.add_node(listener)
    try:
        start = time.monotonic()
        while not plant.loop.done and time.monotonic() - start < 10.0:
            executor.spin_once(timeout_sec=0.05)
        wall = time.monotonic() - start
        for _ in range(20):
            executor.spin_once(timeout_sec=0.02)
    finally:
        executor.shutdown()
        plant.destroy_node()
        listener.destroy_node()
        rclpy.shutdown(context=context)
    steps = plant.loop.n_steps
    assert plant.loop.done and wall >= 0.9 * steps * 0.01, f"{steps} steps in {wall:.3f} s"
    # no controller: every substep is a deadline miss, and the plant flies the trim
    assert plant.deadline_misses == steps
    assert len(applied) == steps
    np.testing.assert_array_equal(np.array(applied), np.tile(plant.cfg.trim, (steps, 1)))
    final = statuses["/plant"][-1]
    assert final.values["done"] == "true" and final.number("deadline_misses") == steps
    assert final.level == diagnostics.WARN


def test_realtime_plant_holds_a_command_for_command_timeout_then_applies_the_safe_command(
    bundle_path,
):
    """A controller that stops (crashed): its last command is held for 0.2 s (20
    substeps), then the plant flies trim + safe_command until the end, and says so."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from fom_sim.plant_node import PlantNode
    from msgs_util import convert, diagnostics, qos, topics

    k_stop, delta, safe = 30, np.array([5.0, 0.5]), [-2.0, 0.1]
    context = Context()
    rclpy.init(context=context, domain_id=_domain_id(64))
    params = {"bundle_path": str(bundle_path), "mode": "realtime", "duration": 1.0}
    params.update(wait_for_graph=False, diagnostics_period=0.2, safe_command=safe)
    plant = PlantNode(
        context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    command = plant.cfg.trim + delta
    applied: dict[int, np.ndarray] = {}
    statuses: dict = {}
    listener = _diagnostics_listener(context, statuses)
    # the graph's writer QoS, its 3-substep deadline included (the plant's reader asks it),
    # from a node named as the command's writer (any other name is an intruder)
    h = plant.cfg.bundle.h
    scripted = rclpy.create_node("controller", context=context)
    talker = scripted.create_publisher(
        WrenchStamped, topics.COMMAND, qos.writer_qos(topics.COMMAND, "realtime", h)
    )
    h_ns = plant.cfg.times.h_ns

    def on_measurement(msg):  # the scripted controller: answers until substep k_stop
        ns = convert.odometry_state(msg)[0]
        if ns // h_ns < k_stop:
            talker.publish(convert.wrench_msg(command, ns))

    def on_applied(msg):
        ns, tau = convert.wrench_command(msg)
        applied[ns // h_ns] = tau

    listen = qos.recorder_qos("realtime")
    listener.create_subscription(Odometry, topics.MEASUREMENT, on_measurement, listen)
    listener.create_subscription(WrenchStamped, topics.APPLIED_COMMAND, on_applied, listen)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(plant)
    executor.add_node(listener)
    executor.add_node(scripted)
    try:
        start = time.monotonic()
        while not plant.loop.done and time.monotonic() - start < 20.0:
            executor.spin_once(timeout_sec=0.02)
        for _ in range(20):
            executor.spin_once(timeout_sec=0.02)
    finally:
        executor.shutdown()
        plant.destroy_node()
        listener.destroy_node()
        scripted.destroy_node()
        rclpy.shutdown(context=context)
    steps = plant.loop.n_steps
    assert plant.loop.done and sorted(applied) == list(range(steps))
    safe_tau = plant.cfg.trim + np.array(safe)
    # the command was flown (or, before the first one arrived, the trim) ...
    early = np.array([applied[k] for k in range(5, k_stop)])
    assert np.all(early == command) or np.all((early == command) | (early == plant.cfg.trim))
    assert np.sum(np.all(early == command, axis=1)) >= k_stop - 10
    # ... held after the controller stopped (< 20 substeps after its last one) ...
    for k in range(k_stop, k_stop + 16):
        np.testing.assert_array_equal(applied[k], command, err_msg=f"substep {k}")
    # ... then the safe command, exactly, to the end
    for k in range(k_stop + 20, steps):
        np.testing.assert_array_equal(applied[k], safe_tau, err_msg=f"substep {k}")
    flown_safe = sum(np.array_equal(applied[k], safe_tau) for k in range(steps))
    assert plant.safe_command_steps == flown_safe >= steps - k_stop - 20
    final = statuses["/plant"][-1]
    assert final.number("safe_command_steps") == flown_safe
    # the stopped controller's writer lost its liveliness (0.5 s after its last write: in
    # one process Fast DDS asserts it by the writes alone, as for a dead process): ERROR
    assert final.level == diagnostics.ERROR and "no live writer of command" in final.message


def test_realtime_graph_publishes_latency_and_deadline_misses_on_diagnostics(bundle_path):
    graph = _InProcessGraph(
        bundle_path, _domain_id(70), mode="realtime", duration=2.0, diagnostics_period=0.5
    )
    statuses: dict = {}
    listener = _diagnostics_listener(graph.context, statuses)
    graph.executor.add_node(listener)
    try:
        wall = graph.spin_until_done(deadline_s=30.0)
        plant = graph.plant
        assert plant.loop.done
    finally:
        listener.destroy_node()
        graph.close()
    assert wall >= 0.9 * 2.0, f"a realtime run of 2 s took {wall:.2f} s"
    final = statuses["/plant"][-1].values
    assert final["done"] == "true"
    for key in ("latency_ms_median", "latency_ms_p99", "latency_ms_max", "deadline_misses"):
        assert float(final[key]) >= 0.0, key
    # the loop closed, and the counts agree: a command in time for its substep was timed,
    # a substep without one is a miss (how many of each depends on the machine's load)
    steps, misses = plant.loop.n_steps, int(final["deadline_misses"])
    samples = int(final["latency_samples"])
    assert samples > 0
    assert steps - misses <= samples <= steps
    assert {"/estimator", "/mpc", "/controller"} <= set(statuses)
    print(
        f"\nrealtime, all nodes in one process: {final['deadline_misses']} deadline misses, "
        f"latency ms median {float(final['latency_ms_median']):.2f}, "
        f"p99 {float(final['latency_ms_p99']):.2f}, max {float(final['latency_ms_max']):.2f}"
    )


# Seconds flown after t = 0 (scenario B flies its 50 s pre-intercept flight first). The
# reference runs of the level-1 bundle enter the convergence ball for good at t = 17.9 s
# (A and B, with and without draws); 25 s leaves 7 s of margin before the final 1 s
# window that metrics() checks, and keeps the four flights at about 2 min.
SCENARIO_SECONDS = 25.0


@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    ("scenario", "draws"),
    [("A", "off"), ("A", "uniform"), ("B", "off"), ("B", "uniform")],
    ids=["A", "A-disturbed", "B", "B-disturbed"],
)
def test_scenario_flown_on_the_graph_reproduces_the_simulator_converges_within_constraints(
    bundle_level1, bundle_path, scenario, draws
):
    from offline.reports.graph_report import flight_metrics
    from offline.reports.scenario_report import fly

    b = bundle_level1
    graph = _InProcessGraph(
        bundle_path,
        _domain_id(50),
        scenario=scenario,
        duration=SCENARIO_SECONDS,
        seed=SEED,
        disturbance=draws,
        noise=draws,
    )
    try:
        wall = graph.spin_until_done(deadline_s=500.0)
        loop = graph.plant.loop
        assert loop.done, f"the plant is at substep {loop.k} of {loop.n_steps}"
        statuses = {node.get_name(): node.status().values for node in graph.nodes}
    finally:
        graph.close()
    ref = fly(b, scenario, draws, SCENARIO_SECONDS, SEED)
    steps = loop.n_steps
    assert len(graph.truth) == steps + 1, f"got {len(graph.truth)} of {steps + 1} ground truths"
    assert len(graph.applied) == steps, f"got {len(graph.applied)} of {steps} applied commands"
    xi = np.array([graph.truth[k] for k in sorted(graph.truth)])
    diff = float(np.max(np.abs(xi - ref.xi)))
    u = np.array([graph.applied[k] for k in sorted(graph.applied)]) - graph.plant.cfg.trim
    out = flight_metrics(xi, u, b, loop.n_pre)
    print(
        f"\nscenario {scenario} ({draws}, seed {SEED}) on the graph in one process: "
        f"max |xi_graph - xi_simulate| = {diff:.3g}, "
        f"{steps * b.h / wall:.2f} x realtime; min margins {out['min_margin']}"
    )
    assert diff <= EQUIVALENCE_TOL
    assert out["converged"], xi[-1]
    assert not out["violated"], out["min_margin"]
    for name, values in statuses.items():
        assert values["rejected_messages"] == 0, (name, values)
        assert values["refused_publications"] == 0, (name, values)
        assert values["writers_matched"], name
    assert statuses["plant"]["retransmissions"] == 0
    assert statuses["mpc"]["failures"] == 0


def test_the_nonlinear_plant_flies_on_the_graph_as_the_simulator_flies_it(
    cfd_level1, bundle_level1, bundle_path, tmp_path
):
    """``plant: nonlinear`` in lockstep: the graph reproduces the reference simulator on
    the nonlinear aircraft exactly, and that run differs from the linear FOM's."""
    import shutil

    from offline.nonlinear.model import write_nonlinear_aircraft
    from offline.reports.scenario_report import fly
    from rompc_core.nonlinear_file import nonlinear_plant

    b = bundle_level1
    path = tmp_path / "controller_bundle.npz"
    shutil.copy(bundle_path, path)
    write_nonlinear_aircraft(cfd_level1, b.fom(), tmp_path)
    seconds = 2.0
    graph = _InProcessGraph(path, _domain_id(5), duration=seconds, seed=SEED, plant="nonlinear")
    try:
        graph.spin_until_done(deadline_s=250.0)
        loop = graph.plant.loop
        assert loop.done, f"the plant is at substep {loop.k} of {loop.n_steps}"
        status = graph.plant.status().values
    finally:
        graph.close()
    plant = nonlinear_plant(tmp_path / "nonlinear_aircraft.npz", b.fom(), b.h)
    ref = fly(b, "A", "off", seconds, SEED, plant=plant)
    lin = fly(b, "A", "off", seconds, SEED)
    xi = np.array([graph.truth[k] for k in sorted(graph.truth)])
    assert xi.shape == ref.xi.shape
    assert float(np.max(np.abs(xi - ref.xi))) <= EQUIVALENCE_TOL
    assert float(np.max(np.abs(xi - lin.xi))) > 1e-9  # it is not the linear plant
    assert status["plant"] == "nonlinear"
    assert float(status["plant_step_ms_median"]) > 0.0
    assert 1.0 <= float(status["newton_iterations_mean"]) <= 30.0


def test_a_running_node_counts_malformed_messages_and_carries_on(bundle_path):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    from msgs_util import convert, qos, topics
    from uav_rompc.controller_node import ControllerNode
    from uav_rompc.estimator_node import EstimatorNode

    context = Context()
    rclpy.init(context=context, domain_id=_domain_id(20))
    params = [Parameter("bundle_path", value=str(bundle_path))]
    estimator = EstimatorNode(context=context, parameter_overrides=params)
    controller = ControllerNode(context=context, parameter_overrides=params)
    talker = rclpy.create_node("garbage_talker", context=context)
    executor = SingleThreadedExecutor(context=context)
    for node in (estimator, controller, talker):
        executor.add_node(node)
    try:
        odom = talker.create_publisher(Odometry, topics.MEASUREMENT, qos.LOCKSTEP)
        est = talker.create_publisher(Float64MultiArray, topics.ESTIMATE, qos.LOCKSTEP)
        bad_odom = convert.odometry_msg(np.zeros(6), 0)
        bad_odom.pose.pose.position.x = float("nan")
        off_grid = convert.odometry_msg(np.zeros(6), 3)  # not a multiple of 0.01 s
        wrong_size = convert.estimate_msg(0, np.zeros(3))  # the ROM has n = 14
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (estimator.rejected < 2 or controller.rejected < 1):
            odom.publish(bad_odom)
            odom.publish(off_grid)
            est.publish(wrong_size)
            for _ in range(5):
                executor.spin_once(timeout_sec=0.02)
        assert estimator.rejected >= 2 and controller.rejected >= 1
        assert not estimator.loop.started and controller.loop.k == 0  # nothing was used
    finally:
        executor.shutdown()
        for node in (estimator, controller, talker):
            node.destroy_node()
        rclpy.shutdown(context=context)


def _start(tmp_path, name, env, *ros_args):
    args = [str(BIN / name), "--ros-args", "--params-file", str(GRAPH_YAML)]
    if name == "plant":
        args += ["--params-file", str(PLANT_YAML)]
    log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 (closed by the caller)
    proc = subprocess.Popen(
        [*args, *ros_args], env=env, stdout=log, stderr=subprocess.STDOUT, text=True
    )
    return proc, log


def test_graph_of_processes_runs_lockstep_and_every_node_exits_cleanly_on_sigint(
    bundle_path, tmp_path
):
    env = dict(os.environ, ROS_DOMAIN_ID=str(_domain_id(30)), PYTHONUNBUFFERED="1")
    params = ["-p", f"bundle_path:={bundle_path}"]
    procs = {}
    try:
        for name in NODES:
            extra = ["-p", "duration:=3", "-p", "noise:=uniform"] if name == "plant" else []
            procs[name] = _start(tmp_path, name, env, *params, *extra)
        plant_log = tmp_path / "plant.log"
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and "run complete" not in plant_log.read_text():
            dead = [n for n, (p, _) in procs.items() if p.poll() is not None]
            assert not dead, f"{dead} exited early:\n" + (tmp_path / f"{dead[0]}.log").read_text()
            time.sleep(0.2)
        assert "run complete" in plant_log.read_text(), plant_log.read_text()
        for proc, _ in procs.values():
            proc.send_signal(signal.SIGINT)
        codes = {name: proc.wait(timeout=20) for name, (proc, _) in procs.items()}
    finally:
        for proc, log in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()
    logs = {name: (tmp_path / f"{name}.log").read_text() for name in procs}
    for name, code in codes.items():
        assert code == 0, f"{name} exited {code}:\n{logs[name]}"
        assert "Traceback" not in logs[name], logs[name]
    print("\n" + logs["plant"].strip().splitlines()[-1])


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (["-p", "bundle_path:=/nonexistent/controller_bundle.npz"], "bundle not found"),
        (["-p", "expected_config_hash:=0123456789abcdef"], "built from another configuration"),
        (["-p", "scenario:=C"], "unknown scenario 'C'; expected one of A, B, state"),
        (["-p", "mode:=replay"], "parameter 'mode' must be one of"),
        (["-p", "duration:=0.013"], "whole number of MPC steps"),
        (["-p", "plant:=cfd"], "parameter 'plant' must be linear or nonlinear"),
        (["-p", "plant:=nonlinear", "-p", "mode:=realtime"], "nonlinear needs mode 'lockstep'"),
        (["-p", "plant:=nonlinear"], "nonlinear_aircraft.npz"),
    ],
    ids=[
        "missing-bundle",
        "other-configuration",
        "unknown-scenario",
        "bad-mode",
        "bad-duration",
        "bad-plant",
        "nonlinear-realtime",
        "nonlinear-without-its-file",
    ],
)
def test_bad_input_stops_the_node_with_a_clear_error_and_exit_code_2(
    bundle_path, tmp_path, params, message
):
    env = dict(os.environ, ROS_DOMAIN_ID=str(_domain_id(40)))
    args = ["-p", f"bundle_path:={bundle_path}", *params]
    proc, log = _start(tmp_path, "plant", env, *args)
    try:
        code = proc.wait(timeout=60)
    finally:
        log.close()
    out = (tmp_path / "plant.log").read_text()
    assert code == 2, out
    assert message in out and "Traceback" not in out, out
