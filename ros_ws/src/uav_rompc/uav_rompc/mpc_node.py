"""The MPC node: the ROMPC quadratic program of paper eq. (14) every 0.05 s.

A thin shell around :class:`uav_rompc.loops.MPCLoop` (with the bundle's
``offline.control.mpc.ROMPC`` and ``NominalROM``). The MPC plans from its own
nominal state: it takes ``x_bar`` once from the controller's ``nominal_state`` at
the hand-over ``t = 0`` and then propagates it itself (loops module docstring).

Topics
    subscribes to ``nominal_state`` (Float64MultiArray ``x_bar``: the hand-over,
    and how far the graph has got) and, in lockstep, ``/clock``; publishes, per MPC
    step j, ``nominal_input`` (``u_bar``, ``x_bar``) and ``plan`` (``x_bar``,
    ``u_plan``, ``x_plan``), both stamped with the grid time ``k_j h``, and
    ``/diagnostics`` (QP solve time median/p99/max, failures, ``deadline_misses`` =
    solves longer than the 0.05 s MPC period).

Pacing: plan j is solved once the graph is within one MPC step of ``k_j``: in
lockstep when ``/clock`` reaches ``k_j - 5`` (the node stops listening to the
nominal state after the hand-over); in realtime on a 20 Hz steady-clock timer, at most two plans per tick,
never more than one MPC step ahead of the controller. Solving ahead is exact
(the nominal trajectory does not depend on the measurements) and keeps the QP off
the critical path. If the very first QP fails the node exits with code 3.

Parameters: the graph's (msgs_util.graph_config).
"""

from __future__ import annotations

from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from msgs_util import convert, topics
from msgs_util.convert import ConversionError, Status
from msgs_util.graph_node import GraphNode, NodeFailure, run_node, summary
from uav_rompc.loops import MPCLoop, Plan, PlannerFailure

MAX_SOLVES_PER_TICK = 2  # realtime: catch up by at most this many plans per timer tick


class MPCNode(GraphNode):
    """ROMPC at 20 Hz on its own nominal state (module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("mpc", **kwargs)
        self.loop = self._make_loop()
        self.k_now = -1  # the graph's substep as far as this node knows
        self.k_clock = -1  # newest /clock substep
        self.solve_seconds: list[float] = []
        self.deadline_misses = 0
        self._last_published: list[Plan] = []
        self.input_pub = self.create_graph_publisher(Float64MultiArray, topics.NOMINAL_INPUT)
        self.plan_pub = self.create_graph_publisher(Float64MultiArray, topics.PLAN)
        self.nominal_sub = self.create_subscription(
            Float64MultiArray,
            topics.NOMINAL_STATE,
            self._on_nominal_state,
            self.qos(topics.NOMINAL_STATE),
        )
        if self.cfg.realtime:
            self.create_timer(self.cfg.bundle.dt, self._on_timer, clock=self.steady)
        else:
            self.create_subscription(Clock, topics.CLOCK, self._on_clock, self.qos(topics.CLOCK))

    def _make_loop(self) -> MPCLoop:
        from offline.control.assembly import loop_parts

        parts = loop_parts(self.cfg.bundle)
        return MPCLoop(parts.planner, parts.nominal, self.cfg.n_pre, self.cfg.steps_per_solve)

    # ------------------------------------------------------------- callbacks
    def _on_clock(self, msg: Clock) -> None:
        try:
            k = self.cfg.times.step(convert.clock_ns(msg))
        except ConversionError as exc:
            return self.reject(topics.CLOCK, exc)
        if k <= self.k_clock:  # the plant repeats a step: re-send the latest plans
            for plan in self._last_published:
                self._publish(plan)
        self.k_clock = max(self.k_clock, k)
        self.k_now = max(self.k_now, k)
        self._solve_due()

    def _on_nominal_state(self, msg: Float64MultiArray) -> None:
        try:
            ns, xbar = convert.nominal_state_of(msg, self.loop.nominal.n)
            k = self.cfg.times.step(ns)
        except ConversionError as exc:
            return self.reject(topics.NOMINAL_STATE, exc)
        self.k_now = max(self.k_now, k - 1)
        if not self.loop.started:
            self.loop.add_nominal_state(k, xbar, realtime=self.cfg.realtime)
            self._solve_due()
            if self.loop.started and not self.cfg.realtime:
                # lockstep: /clock paces the rest; one callback per substep less
                self.destroy_subscription(self.nominal_sub)

    def _on_timer(self) -> None:
        self._solve_due(MAX_SOLVES_PER_TICK)

    # ------------------------------------------------------------------ solve
    def _solve_due(self, limit: int | None = None) -> None:
        solved: list[Plan] = []
        while self.loop.due(self.k_now) and (limit is None or len(solved) < limit):
            try:
                plan = self.loop.solve()
            except PlannerFailure as exc:
                raise NodeFailure(str(exc)) from None
            self.solve_seconds.append(plan.solve_seconds)
            if plan.solve_seconds > self.cfg.bundle.dt:
                self.deadline_misses += 1
            if not plan.ok:
                self.get_logger().warning(f"substep {plan.step}: {plan.status}")
            self._publish(plan)
            solved.append(plan)
        if solved:
            self._last_published = (self._last_published + solved)[-2:]

    def _publish(self, plan: Plan) -> None:
        ns = self.cfg.times.ns(plan.step)
        self.publish(self.input_pub, convert.nominal_input_msg, ns, plan.u_bar, plan.x_bar)
        self.publish(self.plan_pub, convert.plan_msg, ns, plan.x_bar, plan.u_plan, plan.x_plan)

    def current_step(self) -> int:
        return self.k_now

    def status(self) -> Status:
        st = super().status()
        st.values = {
            **st.values,
            "next_plan_step": self.loop.step,
            "solves": self.loop.solves,
            "failures": self.loop.failures,
            "deadline_misses": self.deadline_misses,
            **summary(self.solve_seconds, "solve_ms"),
        }
        st.message = "planning" if self.loop.started else "waiting for the hand-over x_bar"
        bad = self.loop.failures or self.deadline_misses or self.rejected
        st.level = convert.WARN if bad else convert.OK
        return st


def main(args: list[str] | None = None) -> int:
    return run_node(MPCNode, "mpc", args)


if __name__ == "__main__":
    raise SystemExit(main())
