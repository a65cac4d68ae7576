"""The controller node: the control law of paper eq. (16) every 0.01 s.

A thin shell around :class:`uav_rompc.loops.ControllerLoop` (with the bundle's
``ControlLaw`` and ``NominalROM``): ``u_k = u_bar_j + K (x_hat_k - x_bar_k)`` with
``x_bar`` propagated at every substep under the held ``u_bar_j``; before ``t = 0``
(scenario B) it flies the pre-intercept command and drives ``x_bar`` with
``u_bar = u - K (x_hat - x_bar)``.

Topics
    subscribes to ``estimate`` (``x_hat_k``) and ``nominal_input`` (``u_bar_j`` with
    the grid state ``x_bar_{k_j}``, which it adopts at ``k_j``); publishes ``command``
    (WrenchStamped, the absolute ``[T_c, M_c]`` = trim + u, stamped k h), the nominal
    state ``nominal_state`` (``x_bar_k``, as soon as it is known: the MPC's hand-over)
    and ``/diagnostics`` (``late_plans``, ``skipped_steps``).

Event-driven in both modes: the command for substep k is computed when ``x_hat_k``
(and, from ``t = 0`` on, the plan of the current MPC step) is there. In lockstep it
waits for the plan; in realtime it keeps the previous plan when the new one is late.

Parameters: the graph's (msgs_util.graph_config).
"""

from __future__ import annotations

from geometry_msgs.msg import WrenchStamped
from std_msgs.msg import Float64MultiArray

from msgs_util import convert, topics
from msgs_util.convert import ConversionError, Status
from msgs_util.graph_node import GraphNode, run_node
from uav_rompc.loops import ControllerLoop


class ControllerNode(GraphNode):
    """Eq. (16) on the estimate and the MPC's nominal input (module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        self.loop = self._make_loop()
        self.n, self.m = self.loop.law.n, self.loop.law.m
        self.command_pub = self.create_graph_publisher(WrenchStamped, topics.COMMAND)
        self._command = WrenchStamped()  # pre-allocated, filled in per command
        self.nominal_pub = self.create_graph_publisher(Float64MultiArray, topics.NOMINAL_STATE)
        self.create_subscription(
            Float64MultiArray, topics.ESTIMATE, self._on_estimate, self.qos(topics.ESTIMATE)
        )
        self.create_subscription(
            Float64MultiArray,
            topics.NOMINAL_INPUT,
            self._on_nominal_input,
            self.qos(topics.NOMINAL_INPUT),
        )

    def _make_loop(self) -> ControllerLoop:
        from offline.control.assembly import loop_parts

        parts, cfg = loop_parts(self.cfg.bundle), self.cfg
        return ControllerLoop(
            parts.nominal, parts.law, cfg.scenario, cfg.n_pre, cfg.steps_per_solve, cfg.realtime
        )

    def _on_estimate(self, msg: Float64MultiArray) -> None:
        try:
            ns, xhat = convert.estimate_of(msg, self.n)
            k = self.cfg.times.step(ns)
        except ConversionError as exc:
            return self.reject(topics.ESTIMATE, exc)
        self._publish(self.loop.add_estimate(k, xhat))

    def _on_nominal_input(self, msg: Float64MultiArray) -> None:
        try:
            ns, ubar, xbar = convert.nominal_input_of(msg, self.m, self.n)
            k = self.cfg.times.step(ns)
        except ConversionError as exc:
            return self.reject(topics.NOMINAL_INPUT, exc)
        self._publish(self.loop.add_plan(k, ubar, xbar))

    def _publish(self, outputs) -> None:
        for kind, k, value in outputs:
            ns = self.cfg.times.ns(k)
            if kind == "command":
                tau = self.cfg.trim + value
                self.publish(self.command_pub, convert.wrench_msg, tau, ns, out=self._command)
            else:
                self.publish(self.nominal_pub, convert.nominal_state_msg, ns, value)

    def current_step(self) -> int:
        return self.loop.k

    def status(self) -> Status:
        st = super().status()
        st.values = {
            **st.values,
            "step": self.loop.k,
            "late_plans": self.loop.late_plans,
            "skipped_steps": self.loop.skipped,
            "repeats": self.loop.repeats,
        }
        st.message = "running" if self.loop.k else "waiting for the first estimate"
        bad = self.loop.late_plans or self.loop.skipped or self.rejected
        st.level = convert.WARN if bad else convert.OK
        return st


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, "controller", args)


if __name__ == "__main__":
    raise SystemExit(main())
