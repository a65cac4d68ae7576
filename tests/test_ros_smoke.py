"""Smoke tests of the ROS 2 environment: rclpy starts and messages cross DDS.

No mocks: real rclpy, real Fast DDS (rmw_fastrtps_cpp), discovery restricted to the
loopback interface by ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (scripts/setup_env.sh).
Each test runs in its own ROS domain derived from the process id, so test runs that
overlap on one machine do not hear each other.
"""

import json
import os
import subprocess
import sys
import time

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(90)]

# Discovery on loopback takes well under a second here; 10 s leaves room for a
# loaded CI machine without letting a broken set-up hang the suite.
DEADLINE_S = 10.0


def _domain_id(offset: int) -> int:
    # 1..100: inside the range ROS recommends on Linux (0..101), away from the default 0.
    return 1 + (os.getpid() + offset) % 100


def test_two_nodes_in_one_process_exchange_a_string_over_dds():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    context = Context()
    rclpy.init(context=context, domain_id=_domain_id(0))
    received = []
    executor = SingleThreadedExecutor(context=context)
    talker = rclpy.create_node("smoke_talker", context=context)
    listener = rclpy.create_node("smoke_listener", context=context)
    try:
        publisher = talker.create_publisher(String, "smoke_chatter", 10)
        talker.create_timer(0.05, lambda: publisher.publish(String(data="hello from talker")))
        listener.create_subscription(String, "smoke_chatter", received.append, 10)
        executor.add_node(talker)
        executor.add_node(listener)

        start = time.monotonic()
        while not received and time.monotonic() - start < DEADLINE_S:
            executor.spin_once(timeout_sec=0.05)
        elapsed = time.monotonic() - start
    finally:
        executor.shutdown()
        talker.destroy_node()
        listener.destroy_node()
        rclpy.shutdown(context=context)

    assert received, f"no message within {DEADLINE_S} s"
    assert received[0].data == "hello from talker"
    print(f"first message after {elapsed:.3f} s")


# One script, two roles. The talker publishes a Float64MultiArray until the listener's
# reply (the sum of the data) comes back. The listener replies until its standard input
# is closed, which the test does once the talker has exited (the graph API cannot tell
# reliably when a peer that lived under a second has left). Each prints one JSON line
# with what it saw and exits non-zero if nothing arrived before the deadline.
_PEER = r"""
import json, select, sys, time
import rclpy
from std_msgs.msg import Float64MultiArray

role, deadline = sys.argv[1], time.monotonic() + float(sys.argv[2])
rclpy.init()
node = rclpy.create_node("smoke_" + role)
got = []
if role == "talker":
    pub = node.create_publisher(Float64MultiArray, "smoke_data", 10)
    node.create_subscription(Float64MultiArray, "smoke_reply", got.append, 10)
    node.create_timer(0.05, lambda: pub.publish(Float64MultiArray(data=[1.0, 2.5, -3.0])))
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
else:
    pub = node.create_publisher(Float64MultiArray, "smoke_reply", 10)
    node.create_subscription(Float64MultiArray, "smoke_data", got.append, 10)
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    while got and time.monotonic() < deadline:
        pub.publish(Float64MultiArray(data=[float(sum(got[0].data))]))
        rclpy.spin_once(node, timeout_sec=0.05)
        if select.select([sys.stdin], [], [], 0)[0] and not sys.stdin.read(1):
            break  # end of input: the test says the talker is done
print(json.dumps({"role": role, "data": list(got[0].data) if got else None}))
node.destroy_node()
rclpy.shutdown()
sys.exit(0 if got else 1)
"""


def test_two_processes_exchange_float_arrays_over_dds():
    env = dict(os.environ, ROS_DOMAIN_ID=str(_domain_id(50)))  # keeps the LOCALHOST range
    procs = {
        role: subprocess.Popen(
            [sys.executable, "-c", _PEER, role, str(DEADLINE_S)],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for role in ("listener", "talker")
    }
    results = {}
    try:
        for role in ("talker", "listener"):  # the talker first: its exit ends the listener
            proc = procs[role]
            try:
                out, err = proc.communicate(timeout=DEADLINE_S + 20)
                results[role] = (proc.returncode, out, err)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
                results[role] = ("killed after time-out", out, err)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()

    for role, (code, out, err) in results.items():
        assert code == 0, f"{role} exited {code}\nstdout:\n{out}\nstderr:\n{err}"
    listener = json.loads(results["listener"][1].strip().splitlines()[-1])
    talker = json.loads(results["talker"][1].strip().splitlines()[-1])
    assert listener["data"] == [1.0, 2.5, -3.0]
    assert talker["data"] == [0.5]
