"""Supervision of the realtime graph (msgs_util.qos, msgs_util.graph_node "Supervision"):
the loop's streams carry a QoS deadline of three substeps, and a node whose input stops
says so on /diagnostics at once. A frozen plant (SIGSTOP) is reported by the estimator,
the MPC and the controller as a stale input (WARN, within three substeps), and by the
estimator, which reads the plant's streams, as a writer that lost its liveliness (ERROR,
after the 0.5 s lease); the flight goes on when it is released (SIGCONT)."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
from test_graph_validation import GRAPH_YAML, PLANT_YAML, REALTIME_YAML, _start

pytestmark = [pytest.mark.ros]

SECONDS = 6.0
FREEZE_AT = 2.5  # s of wall time after the plant's start
FREEZE_FOR = 1.2  # s: 120 missed substeps, longer than the 0.5 s liveliness lease


def test_supervised_streams_have_a_three_substep_deadline_on_both_ends():
    from msgs_util import qos, topics

    h = 0.01
    for topic in qos.SUPERVISED:
        reader, writer = qos.topic_qos(topic, "realtime", h), qos.writer_qos(topic, "realtime", h)
        assert reader.deadline.nanoseconds == writer.deadline.nanoseconds == 30_000_000, topic
        lease = reader.liveliness_lease_duration.nanoseconds
        assert lease == writer.liveliness_lease_duration.nanoseconds == 500_000_000, topic
        assert reader.depth == qos.SUPERVISED_DEPTH > 1, topic  # a burst keeps the real one
    lockstep = qos.topic_qos(topics.MEASUREMENT, "lockstep", h)
    unsupervised = qos.topic_qos(topics.NOMINAL_INPUT, "realtime", h)
    for profile in (lockstep, unsupervised, qos.recorder_qos("realtime", topics.MEASUREMENT)):
        assert profile.deadline.nanoseconds == 0  # none: matches any writer
        assert profile.liveliness_lease_duration.nanoseconds == 0  # infinite


def _reports(seen, node: str, level: int, text: str, topic: str, t0: float, t1: float):
    """``(time, values)`` of the statuses of ``node`` at ``level`` whose message says
    ``text`` about ``topic``, sent between ``t0`` and ``t1``."""
    return [
        (t, v)
        for t, name, lv, message, v in seen
        if name == node and lv == level and text in message
        and topic in message.split(text)[1] and t0 < t < t1
    ]  # fmt: skip


@pytest.mark.timeout(240)
def test_a_frozen_plant_is_reported_within_three_substeps_and_the_flight_goes_on(
    bundle_level1_file, tmp_path
):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from msgs_util import convert, diagnostics, qos, topics

    domain = 1 + (os.getpid() + 23) % 100
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ros = ["--ros-args", "--params-file", str(GRAPH_YAML), "--params-file", str(REALTIME_YAML)]
    ros += ["-p", f"bundle_path:={bundle_level1_file}", "-p", "mode:=realtime"]
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    listener = rclpy.create_node("supervision_listener", context=context)
    seen: list[tuple[float, str, int, str, dict]] = []  # wall, node, level, message, values

    def on_diagnostics(msg):
        try:
            statuses = diagnostics.diagnostics_of(msg)[1]
        except convert.ConversionError:
            return
        for st in statuses:
            seen.append((time.monotonic(), st.name.strip("/"), st.level, st.message, st.values))

    listener.create_subscription(
        DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, qos.DIAGNOSTICS
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(listener)
    stop = threading.Event()
    spinner = threading.Thread(
        target=lambda: [executor.spin_once(timeout_sec=0.02) for _ in iter(stop.is_set, True)]
    )
    spinner.start()
    procs = {}
    try:
        for name in ("estimator", "mpc", "controller"):
            procs[name] = _start(tmp_path, name, env, *ros)
        plant_args = [*ros, "--params-file", str(PLANT_YAML), "-p", f"duration:={SECONDS}"]
        plant_args += ["-p", "shutdown_when_done:=true"]
        procs["plant"] = _start(tmp_path, "plant", env, *plant_args)
        plant = procs["plant"][0]
        deadline = time.monotonic() + 120.0
        log = tmp_path / "plant.log"
        while "run of scenario" not in log.read_text() and time.monotonic() < deadline:
            assert plant.poll() is None, log.read_text()
            time.sleep(0.05)
        time.sleep(FREEZE_AT)
        frozen_at = time.monotonic()
        plant.send_signal(signal.SIGSTOP)
        time.sleep(FREEZE_FOR)
        plant.send_signal(signal.SIGCONT)
        released_at = time.monotonic()
        assert plant.wait(timeout=120) == 0, log.read_text()[-3000:]
        codes = {}
        for name in ("estimator", "mpc", "controller"):
            procs[name][0].send_signal(signal.SIGINT)
            codes[name] = procs[name][0].wait(timeout=30)
    finally:
        for proc, handle in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            handle.close()
        stop.set()
        spinner.join(timeout=5)
        executor.shutdown()
        listener.destroy_node()
        rclpy.shutdown(context=context)
    assert set(codes.values()) == {0}, codes
    inputs = {"estimator": "measurement", "mpc": "nominal_state", "controller": "estimate"}
    latency = {}
    for node, topic in inputs.items():
        warned = _reports(
            seen, node, diagnostics.WARN, "stale input: no", topic, frozen_at, released_at + 0.2
        )
        assert warned, (node, [s[3] for s in seen if s[1] == node])
        latency[node] = warned[0][0] - frozen_at
        final = [v for t, name, _, _, v in seen if name == node][-1]
        # the freeze, and the end of the run once the plant had stopped
        assert int(final[f"stale_episodes_{topic}"]) >= 2, final
        assert int(final[f"deadline_missed_{topic}"]) >= int(final[f"stale_episodes_{topic}"])
        if node != "estimator":
            continue  # its input's writer (the estimator, the controller) is alive: WARN
        # the frozen process stops asserting its liveliness (0.5 s lease): ERROR, then
        # back once it is released
        dead = _reports(
            seen, node, diagnostics.ERROR, "no live writer of", topic, frozen_at + 0.3,
            released_at + 0.5,
        )  # fmt: skip
        assert dead, (node, [(round(s[0] - frozen_at, 2), s[3]) for s in seen if s[1] == node])
        assert int(dead[0][1][f"writers_not_alive_{topic}"]) >= 1
        after = [s for s in seen if s[1] == node and s[0] > released_at + 0.5]
        assert after and "no live writer" not in after[0][3], after[:1]  # alive again
    print(f"\nfrozen plant reported after (s): {latency}")
    # three substeps of 10 ms and the status on its way; generous for a loaded machine
    assert max(latency.values()) < 0.4, latency
    plant_final = [v for _, name, _, _, v in seen if name == "plant"][-1]
    assert plant_final["done"] == "true"
