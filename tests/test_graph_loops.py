"""The nodes' loops (rompc_core.plant_loop, rompc_core.loops) against the reference simulator.

No ROS here: the loops are wired together in Python in the order the lockstep graph
delivers messages (and in scrambled orders), to show that splitting
``rompc_core.simulator.simulate`` over four nodes changes no floating-point
operation: the trajectories agree bit for bit. The ROS graph itself is tested in
test_graph_lockstep.py.
"""

import dataclasses

import numpy as np
import pytest

from offline.reports.scenario_report import fly
from rompc_core.assembly import loop_parts, scenario_from_bundle
from rompc_core.loops import ControllerLoop, EstimatorLoop, MPCLoop, PlannerFailure
from rompc_core.plant_loop import PlantLoop

SEED = 11


def _reference(b, name, duration, draws, wrap=None):
    return fly(b, name, draws, duration, SEED, wrap_planner=wrap)


class _Graph:
    """The four loops, with the messages of a lockstep graph delivered between them."""

    def __init__(self, b, name, duration, draws, rng=None, wrap=lambda planner: planner):
        sc = scenario_from_bundle(b, name)
        q = loop_parts(b)
        self.n_pre = round(-sc.t_start / b.h)
        s = b.substeps
        self.plant = PlantLoop(
            q.plant,
            sc,
            duration,
            steps_per_solve=s,
            disturbance=draws,
            noise=draws,
            d_max=b.d_box,
            v_max=b.v_box,
            seed=SEED,
        )
        self.est = EstimatorLoop(q.estimator, sc.xhat0, b.rom_Cr, realtime=False)
        self.ctl = ControllerLoop(q.nominal, q.law, sc, self.n_pre, s, realtime=False)
        self.mpc = MPCLoop(wrap(q.planner), q.nominal, self.n_pre, s)
        self.trim = b.trim  # the controller sends trim + u, the plant takes the trim off
        self.rng = rng  # shuffles the deliveries of one substep when given
        self.commands = {}
        self.clock = 0
        self.xbar = {}

    def _deliver(self, messages):
        queue = list(messages)
        while queue:
            if self.rng is not None:
                self.rng.shuffle(queue)
            topic, k, value = queue.pop(0)
            if topic == "estimate":
                out = self.ctl.add_estimate(k, value)
                queue += [(kind, j, v) for kind, j, v in out]
            elif topic == "nominal_state":
                self.xbar[k] = value
                self.mpc.add_nominal_state(k, value)
                queue += self._solve()
            elif topic == "nominal_input":
                queue += list(self.ctl.add_plan(k, *value))
            elif topic == "command":
                self.commands[k] = value
            elif topic == "measurement":
                queue += [("estimate", j, x) for j, x in self.est.add_measurement(k, value)]
            elif topic == "applied":
                queue += [("estimate", j, x) for j, x in self.est.add_applied(k, value)]

    def _solve(self):
        out = []
        while self.mpc.due(self.clock):
            plan = self.mpc.solve()
            out.append(("nominal_input", plan.step, (plan.u_bar, plan.x_bar)))
        return out

    def run(self):
        truth = [self.plant.truth()]
        self._deliver([("measurement", 0, self.plant.measurement())])
        while not self.plant.done:
            k = self.plant.k
            u = (self.trim + self.commands.pop(k)) - self.trim
            self.plant.advance(u)
            truth.append(self.plant.truth())
            self.clock = self.plant.k
            out = [("applied", k, u)] + self._solve()
            if not self.plant.done:
                out.append(("measurement", self.plant.k, self.plant.measurement()))
            self._deliver(out)
        return np.array(truth)


@pytest.mark.parametrize(
    ("name", "duration", "draws"),
    [("A", 10.0, "uniform"), ("A", 5.0, "vertices"), ("A", 5.0, "off"), ("B", 5.0, "uniform")],
)
def test_loops_wired_like_the_lockstep_graph_reproduce_simulate_bit_for_bit(
    bundle_level1, name, duration, draws
):
    ref = _reference(bundle_level1, name, duration, draws)
    graph = _Graph(bundle_level1, name, duration, draws)
    xi = graph.run()
    assert xi.shape == ref.xi.shape
    diff = np.max(np.abs(xi - ref.xi))
    print(f"scenario {name}, {draws}: max |xi_graph - xi_simulate| = {diff:.3g}")
    assert diff == 0.0
    # the controller's nominal state is the simulator's at every substep
    xbar = np.array([graph.xbar[k] for k in range(ref.xbar.shape[0] - 1)])
    assert np.array_equal(xbar, ref.xbar[:-1])


def test_loops_do_not_depend_on_the_order_in_which_messages_arrive(bundle_level1):
    # DDS keeps the order within one topic only: estimates, plans, applied commands
    # and measurements of one substep may come in any order.
    ref = _reference(bundle_level1, "A", 3.0, "uniform")
    xi = _Graph(bundle_level1, "A", 3.0, "uniform", rng=np.random.default_rng(0)).run()
    assert np.array_equal(xi, ref.xi)


def test_repeated_messages_are_answered_with_the_latest_output(bundle_level1):
    b = bundle_level1
    sc = scenario_from_bundle(b, "A")
    q = loop_parts(b)
    est = EstimatorLoop(q.estimator, sc.xhat0, b.rom_Cr, realtime=False)
    y0 = np.zeros(6)
    first = est.add_measurement(0, y0)
    assert [k for k, _ in first] == [0]
    again = est.add_measurement(0, y0)  # the plant re-sent step 0
    assert [k for k, _ in again] == [0] and np.array_equal(again[0][1], first[0][1])
    ctl = ControllerLoop(q.nominal, q.law, sc, 0, b.substeps, realtime=False)
    out = ctl.add_estimate(0, first[0][1])
    assert out == [] or [kind for kind, _, _ in out] == ["nominal_state"]
    assert ctl.add_estimate(0, first[0][1])[0][0] == "nominal_state"  # x_bar_0 re-sent


def test_realtime_estimator_fills_a_lost_measurement_with_its_prediction(bundle_level1):
    b = bundle_level1
    sc = scenario_from_bundle(b, "A")
    est = EstimatorLoop(loop_parts(b).estimator, sc.xhat0, b.rom_Cr, realtime=True)
    u = np.zeros(2)
    est.add_measurement(0, sc.xf0[:6])
    est.add_applied(0, u)
    # y_1 is lost; u_1 and the next measurement arrive
    out = est.add_applied(1, u)
    out += est.add_measurement(2, sc.xf0[:6])
    assert [k for k, _ in out] == [2] and est.filled == 1
    assert np.all(np.isfinite(out[-1][1]))


class _FlakyPlanner:
    """The real ROMPC, with its verdict turned to 'failed' on the given solves."""

    def __init__(self, planner, fail_at):
        self.planner, self.fail_at, self.count = planner, set(fail_at), 0

    def solve(self, x0):
        sol = self.planner.solve(x0)
        self.count += 1
        if self.count in self.fail_at:
            sol = dataclasses.replace(sol, ok=False, status="injected failure")
        return sol

    def shifted_plan(self, previous):
        return self.planner.shifted_plan(previous)


def test_a_failed_qp_falls_back_to_the_shifted_plan_exactly_like_simulate(bundle_level1):
    def wrap(planner):
        return _FlakyPlanner(planner, fail_at={3, 4, 10})

    ref = _reference(bundle_level1, "A", 2.0, "uniform", wrap=wrap)
    graph = _Graph(bundle_level1, "A", 2.0, "uniform", wrap=wrap)
    xi = graph.run()
    assert int(np.count_nonzero(~ref.plan_ok)) == 3 and graph.mpc.failures == 3
    assert np.array_equal(xi, ref.xi)


def test_a_failure_of_the_very_first_qp_is_fatal(bundle_level1):
    def wrap(planner):
        return _FlakyPlanner(planner, fail_at={1})

    with pytest.raises(PlannerFailure, match="QP failed at substep 0"):
        _Graph(bundle_level1, "A", 1.0, "off", wrap=wrap).run()


def test_realtime_controller_waits_for_the_first_plan_and_counts_only_a_kept_plan_late(
    bundle_level1,
):
    b = bundle_level1
    sc = scenario_from_bundle(b, "A")
    q = loop_parts(b)
    s = b.substeps
    ctl = ControllerLoop(q.nominal, q.law, sc, 0, s, realtime=True)
    mpc = MPCLoop(q.planner, q.nominal, 0, s)
    xhat = np.zeros(q.nominal.n)
    # substep 0: the nominal state goes out first; the plan is solved from it
    out = ctl.add_estimate(0, xhat)
    assert [kind for kind, _, _ in out] == ["nominal_state"] and ctl.late_plans == 0
    mpc.add_nominal_state(0, out[0][2], realtime=True)
    plan = mpc.solve()
    out = ctl.add_plan(plan.step, plan.u_bar, plan.x_bar, plan.mode)
    assert out[0][0] == "command" and ctl.late_plans == 0
    # substeps 1 .. s: the plan of step 1 (substep s) does not come; the first plan is
    # kept, propagated, and counted late once it is a whole MPC step old
    for k in range(1, s + 1):
        out = ctl.add_estimate(k, xhat)
        assert "command" in [kind for kind, _, _ in out], k
    assert ctl.late_plans == 1 and ctl.skipped == 0
