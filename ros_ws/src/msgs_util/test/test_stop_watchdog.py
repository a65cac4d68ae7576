"""StopWatchdog: a stopping process that hangs is ended, with the stage named; a
disarmed watchdog never fires."""

import subprocess
import sys

HANGS = """
import time
from msgs_util.graph_node import StopWatchdog
w = StopWatchdog("plant")
w.code = 3
w.arm(0.3, "teardown (executor, nodes, rclpy)")
time.sleep(60)  # a middleware call that does not return
"""

RETURNS = """
import time
from msgs_util.graph_node import StopWatchdog
w = StopWatchdog("plant")
w.arm(0.3, "teardown")
w.disarm()
time.sleep(0.8)
print("done")
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=50
    )


def test_a_hanging_stop_is_ended_with_the_stage_named_and_the_exit_code_kept():
    r = _run(HANGS)
    assert r.returncode == 3, r.stderr
    assert "plant: warning: teardown (executor, nodes, rclpy) did not end within 0.3 s" in r.stderr


def test_a_disarmed_watchdog_does_not_fire():
    r = _run(RETURNS)
    assert r.returncode == 0 and r.stdout.strip() == "done", r.stderr
