"""bench.mpc_step's peers solve the same QP as ours: the formulations it builds from the
data agree with the controller's, the warm starts shift the right rows, every peer at
its benchmark settings reaches our accuracy along a closed loop with active rows, and the
timing loop and the tolerance calibration do what the benchmark says they do."""

import importlib.util

import numpy as np
import pytest

from bench.mpc_step import ACC_REL_OBJECTIVE, ACC_VIOLATION, calibrate, judge_records, run_peer
from bench.qp_forms import CondensedQP, SparseQP, shift_duals
from bench.qp_peers import PEERS, Peer
from offline.synthesis.terminal_set import terminal_ingredients
from rompc_core.mpc import ROMPC, MPCData
from rompc_core.nominal import NominalROM
from rompc_core.systems import zoh


def _box(bounds):
    b = np.asarray(bounds, float)
    return np.vstack([np.eye(b.size), -np.eye(b.size)]), np.concatenate([b, b])


def _oscillator() -> MPCData:
    """Two lightly damped oscillators (12 and 5 rad/s), |x_1| <= 1, |u| <= 30, planned every
    0.1 s with the rows between 5 substeps and a terminal set: a small eq. (14) with
    every kind of row of the bundle's."""
    a_c = np.zeros((4, 4))
    a_c[:2, :2] = [[0.0, 1.0], [-144.0, -0.5]]
    a_c[2:, 2:] = [[0.0, 1.0], [-25.0, -0.3]]
    b_c = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.5, 1.0]])
    a, b = zoh(a_c, b_c, 0.1)
    sub = NominalROM(a_c, b_c, dt=0.02).intersample_maps(5)
    q, r = np.diag([1.0, 1e-3, 1.0, 1e-3]), np.eye(2)
    hx, hx_rhs = _box([1.0, 20.0, 1.0])
    hx = np.hstack([hx, np.zeros((hx.shape[0], 1))])
    hu, hu_rhs = _box([30.0, 30.0])
    ti = terminal_ingredients(a, b, q, r, hx, hx_rhs, hu, hu_rhs, sub=sub)
    return MPCData(
        A=a, B=b, Q=q, R=r, P=ti.P, N=12, hx=hx, hx_rhs=hx_rhs, hu=hu, hu_rhs=hu_rhs,
        Gf=ti.terminal_set.G, gf=ti.terminal_set.g, K_t=ti.K_t, sub_A=sub[0], sub_B=sub[1],
    )  # fmt: skip


@pytest.fixture(scope="module")
def problem():
    """The QP, our plans along a 12-step closed loop from a state that makes rows bind,
    and their costs (our plans are certified: the reference here)."""
    d = _oscillator()
    ours = ROMPC(d)
    x, states, plans = np.array([0.95, -10.0, 0.95, -6.0]), [], []
    for _ in range(12):
        sol = ours.solve(x)
        assert sol.ok, sol.status
        states.append(x)
        plans.append(sol)
        x = sol.x_plan[1]
    return d, np.array(states), plans


def test_the_closed_loop_has_states_with_active_rows(problem):
    _, _, plans = problem
    active = [int(s.status.split(", ")[-1].split()[0]) for s in plans]
    assert sum(a > 0 for a in active) >= 3, [s.status for s in plans]


def test_condensed_qp_from_the_sparse_data_equals_the_controllers(problem):
    d, states, _ = problem
    cqp = CondensedQP(SparseQP(d))
    judge = ROMPC(d)
    rng = np.random.default_rng(1)
    for x0 in states[:3]:
        g, w, _ = judge.constraint_rows(x0)
        q, w_b = cqp.terms(x0)
        scale = max(1.0, float(np.abs(g).max()))
        assert np.max(np.abs(cqp.g - g)) <= 1e-10 * scale
        assert np.max(np.abs(w_b - w)) <= 1e-10 * max(1.0, float(np.abs(w).max()))
        # J(U) - (1/2 U'HU + q'U) is the x0 term alone: the same for any U
        consts, costs = [], []
        for _ in range(3):
            u = rng.normal(size=d.N * d.m)
            costs.append(judge.evaluate(x0, u.reshape(d.N, d.m)).cost)
            consts.append(costs[-1] - 0.5 * u @ cqp.hess @ u - q @ u)
        assert np.ptp(consts) <= 1e-10 * max(costs), (consts, costs)


def test_shifted_sparse_plan_holds_the_dynamics_from_the_next_state(problem):
    d, _, plans = problem
    qp = SparseQP(d)
    sol = plans[0]
    z = np.concatenate([sol.x_plan[1:].ravel(), sol.u_plan.ravel()])
    z1 = qp.shifted(z)
    _, up = qp.bounds(sol.x_plan[1])
    dyn = qp.rows[: qp.n_eq] @ z1
    assert np.max(np.abs(dyn - up[: qp.n_eq])) <= 1e-12 * max(1.0, float(np.abs(z).max()))
    np.testing.assert_array_equal(qp.inputs(z1)[:-1], sol.u_plan[1:])
    np.testing.assert_allclose(qp.inputs(z1)[-1], d.K_t @ sol.x_plan[-1], rtol=1e-12)


def test_shift_duals_moves_each_stage_block_one_stage_on():
    y = np.arange(1.0, 12.0)  # rows: block (0, 4, 2), one untouched row, block (5, 6, 3)
    out = shift_duals(y, [(0, 4, 2), (5, 6, 3)])
    np.testing.assert_array_equal(out, [3, 4, 0, 0, 5, 9, 10, 11, 0, 0, 0])
    kept = shift_duals(y, [(0, 4, 2)], keep_last=(0,))
    np.testing.assert_array_equal(kept[:4], [3, 4, 3, 4])


# a tolerance of each peer's ladder at which it reaches our accuracy on this small QP (the
# benchmark calibrates its own on the bundle, docs/benchmarks.md)
SETTINGS = {
    "osqp-condensed": 1e-9,
    "osqp-sparse": 1e-10,
    "clarabel-sparse": 1e-10,
    "clarabel-condensed": 1e-8,
    "piqp-dense": 1e-8,
    "piqp-multistage": 1e-8,
    "qpoases": None,
    "hpipm": 1e-8,
    "rompc-osqp": None,
    "do-mpc": 1e-8,
}


@pytest.mark.parametrize("key", list(PEERS))
def test_every_peer_reaches_our_accuracy_along_the_closed_loop(problem, key):
    factory, _, _, module = PEERS[key]
    # every peer is pinned in the dev extra: a missing one is a packaging error, not a skip
    assert importlib.util.find_spec(module) is not None, f"{module} is not installed"
    d, states, plans = problem
    qp = SparseQP(d)
    ctx = type("Ctx", (), {"qp": qp, "cqp": CondensedQP(qp), "d": d, "dt": 0.1})
    peer = factory(ctx, SETTINGS[key])
    judge = ROMPC(d)
    ref_cost = {x.tobytes(): s.cost for x, s in zip(states, plans, strict=True)}
    records = run_peer(peer, {"loop": states}, {"loop": list(range(len(states)))})
    judge_records(judge, records, ref_cost)
    worst = max(records, key=lambda r: (r["violation"], r["rel_objective"]))
    # our accuracy (1e-9, 1e-9), with 10x room: this small QP is not the bundle's
    for r in records:
        assert r["violation"] <= 10 * ACC_VIOLATION, worst
        assert r["rel_objective"] <= 10 * ACC_REL_OBJECTIVE, worst


class _Perturbed(Peer):
    """Our plan plus ``tol`` on every input: how accurate it is depends on ``tol``."""

    warm = True

    def __init__(self, d, plans, tol):
        super().__init__()
        self.d, self.plans, self.tol, self.log = d, plans, tol, []

    def reset(self):
        self.log.append("reset")

    def solve(self, x0):
        k = int(np.argmin([np.linalg.norm(p.x_plan[0] - x0) for p in self.plans]))
        self.log.append(k)
        self._count("ok")
        return self.plans[k].u_plan + self.tol


def test_run_peer_solves_the_state_before_each_timed_one_and_starts_each_scenario_cold(problem):
    d, states, plans = problem
    peer = _Perturbed(d, plans, 0.0)
    records = run_peer(peer, {"loop": states}, {"loop": [0, 3, 4, 9]})
    assert [r["index"] for r in records] == [0, 3, 4, 9]
    # one untimed solve, then cold at 0; 2 before 3; 4 follows 3 directly; 8 before 9
    assert peer.log == [1, "reset", 0, 2, 3, 4, 8, 9]


def test_calibration_takes_the_loosest_tolerance_whose_plans_reach_our_accuracy(problem):
    d, states, plans = problem
    judge = ROMPC(d)
    ref_cost = {x.tobytes(): s.cost for x, s in zip(states, plans, strict=True)}
    tol, peer, record = calibrate(
        lambda t: _Perturbed(d, plans, t), (1e-1, 0.0, -1.0), {"loop": states}, 6,
        judge, ref_cost,
    )  # fmt: skip
    assert tol == 0.0 and peer.tol == 0.0
    assert [r["tol"] for r in record] == [1e-1, 0.0]  # stops at the first that reaches
    assert [r["reached"] for r in record][-1] == record[-1]["n"] == 6
    assert record[0]["reached"] < 6
