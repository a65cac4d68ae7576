"""Terminal ingredients (paper IV.B): X_f positively invariant, admissible, maximal, certified."""

import time
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog

from offline.synthesis.gains import dlqr
from offline.synthesis.terminal_set import (
    TerminalSetError,
    invariance_certificate,
    maximal_invariant_set,
    prune_redundant,
    terminal_ingredients,
)
from rompc_core.systems import zoh

ROM26 = Path(__file__).parent / "data" / "rom26.npz"
# paper V bounds, [dp_x, dp_z, dtheta, dp_x_dot, dp_z_dot, dtheta_dot] and [dT_c, dM_c]
X_MAX = np.array([50.0, 10.0, np.deg2rad(10.0), 20.0, 5.0, np.deg2rad(10.0)])
U_MAX = np.array([100.0, 50.0])


def _box(bounds):
    n = len(bounds)
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([bounds, bounds])


def _samples_inside(ts, n, rng, count=2000, boundary_share=0.0):
    """Points of X_f: random directions scaled to a random fraction of the ray.

    A share of the points is put exactly on the boundary (fraction 1), where a
    violation of invariance would show first; directions along which X_f is
    unbounded are dropped.
    """
    z = rng.standard_normal((count, n))
    gz = z @ ts.G.T
    with np.errstate(divide="ignore"):
        t = np.where(gz > 0, ts.g / gz, np.inf).min(axis=1)
    frac = rng.uniform(0, 1, count) ** (1.0 / n)
    frac[: int(boundary_share * count)] = 1.0
    keep = np.isfinite(t)
    return (z * (t * frac)[:, None])[keep]


def _lp_vertices(ts, rng, count):
    """Maximisers of random objectives ``c = G' lam`` (lam >= 0, so bounded) over X_f."""
    out = []
    for _ in range(count):
        lam = rng.exponential(size=ts.G.shape[0]) * (rng.uniform(size=ts.G.shape[0]) < 0.1)
        res = linprog(-(ts.G.T @ lam), A_ub=ts.G, b_ub=ts.g, bounds=(None, None), method="highs")
        assert res.status == 0
        out.append(res.x)
    return np.array(out)


@pytest.fixture
def double_integrator():
    a, b = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0.1)
    k, _ = dlqr(a, b, np.eye(2), np.eye(1))
    h, hb = _box([1.0, 0.5])
    f, fb = _box([0.3])
    return a, b, k, np.vstack([h, f @ k]), np.concatenate([hb, fb])


@pytest.fixture(scope="module")
def rom26_ingredients():
    """Terminal ingredients of the 26-state ROM at 60 % of the paper V bounds."""
    d = np.load(ROM26)
    cx = np.hstack([np.eye(6), np.zeros((6, d["Ad"].shape[0] - 6))])
    hx, hx_rhs = _box(0.6 * X_MAX)
    hu, hu_rhs = _box(0.6 * U_MAX)
    t0 = time.perf_counter()
    ti = terminal_ingredients(d["Ad"], d["Bd"], d["Q"], d["R"], hx @ cx, hx_rhs, hu, hu_rhs)
    seconds = time.perf_counter() - t0
    g0 = np.vstack([hx @ cx, hu @ ti.K_t])
    return d, ti, g0, np.concatenate([hx_rhs, hu_rhs]), seconds


def test_invariant_set_is_invariant_and_admissible(double_integrator):
    a, b, k, g, h = double_integrator
    ts = maximal_invariant_set(a + b @ k, g, h)
    rng = np.random.default_rng(0)
    x = _samples_inside(ts, 2, rng, boundary_share=0.5)
    assert ts.contains(x).all()
    # 1e-9: LP tolerance of the recursion on unit-norm rows
    assert ts.contains(x @ (a + b @ k).T).all(), "a point of X_f left it in one step"
    assert np.all(x @ g.T <= h + 1e-9), "X_f violates the constraints it lies in"


def test_invariant_set_is_maximal(double_integrator):
    # points just outside X_f leave the constraint set within finitely many steps
    a, b, k, g, h = double_integrator
    acl = a + b @ k
    ts = maximal_invariant_set(acl, g, h)
    rng = np.random.default_rng(1)
    outside = _samples_inside(ts, 2, rng, 500)
    outside = outside / np.max(outside @ ts.G.T / ts.g, axis=1)[:, None] * 1.05
    violated = np.zeros(len(outside), dtype=bool)
    xs = outside.copy()
    for _ in range(ts.iterations + 1):
        violated |= np.any(xs @ g.T > h + 1e-9, axis=1)
        xs = xs @ acl.T
    assert violated.all()


def test_dead_row_elimination_gives_the_set_of_the_full_recursion(double_integrator):
    # O_k with every row G A^j, j <= k (no row ever skipped) equals the computed X_f:
    # each row of one is implied by the other (LP maxima within 1e-9 of the rhs)
    a, b, k, g, h = double_integrator
    acl = a + b @ k
    ts = maximal_invariant_set(acl, g, h)
    full = np.vstack([g @ np.linalg.matrix_power(acl, j) for j in range(ts.iterations + 1)])
    full_rhs = np.tile(h, ts.iterations + 1)
    for rows, rhs, other, other_rhs in ((full, full_rhs, ts.G, ts.g), (ts.G, ts.g, full, full_rhs)):
        for c, d in zip(rows, rhs, strict=True):
            res = linprog(-c, A_ub=other, b_ub=other_rhs, bounds=(None, None), method="highs")
            assert res.status == 0 and -res.fun <= d + 1e-9 * max(1.0, abs(d))


def test_certificate_is_clean_for_the_invariant_set_and_flags_a_box(double_integrator):
    a, b, k, g, h = double_integrator
    acl = a + b @ k
    ts = maximal_invariant_set(acl, g, h)
    assert ts.invariance_slack <= 1e-9 and ts.admissibility_slack <= 1e-9
    # the state box itself is not invariant under the LQR closed loop
    box, box_rhs = _box([1.0, 0.5])
    inv, _, _ = invariance_certificate(acl, box, box_rhs)
    assert inv > 1e-3


def test_redundant_rows_are_pruned():
    a = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 1.0], [1.0, 0.0]])
    b = np.array([1.0, 1.0, 1.0, 1.0, 5.0, 2.0])  # x + y <= 5 and x <= 2 are implied
    ap, bp = prune_redundant(a, b)
    assert ap.shape[0] == 4
    assert np.allclose(np.sort(bp), 1.0)


def test_unstable_terminal_law_is_refused():
    with pytest.raises(TerminalSetError, match="Schur"):
        maximal_invariant_set(np.array([[1.1]]), np.array([[1.0], [-1.0]]), np.ones(2))


def test_too_few_iterations_raise_with_the_setting_named(double_integrator):
    a, b, k, g, h = double_integrator
    with pytest.raises(TerminalSetError, match="max_iter = 2"):
        maximal_invariant_set(a + b @ k, g, h, max_iter=2)


def test_terminal_ingredients_on_rom26_terminate_certified_within_a_minute(rom26_ingredients):
    # the 26-state ROM: slowest closed-loop pole |z| = 0.991; the old recursion never ended
    d, ti, _, _, seconds = rom26_ingredients
    ts = ti.terminal_set
    assert seconds < 60.0
    assert ts.iterations < 1000 and ts.G.shape[0] > 0
    # LP certificate on unit rows; 1e-9 = LP feasibility tolerance of the construction
    assert ti.certificate_slack <= 1e-9
    # P solves the DARE of the ZOH ROM, and K_t is its gain
    a, b, q, r = d["Ad"], d["Bd"], d["Q"], d["R"]
    ak = a + b @ ti.K_t
    lyap = ak.T @ ti.P @ ak - ti.P + q + ti.K_t.T @ r @ ti.K_t
    assert np.max(np.abs(lyap)) <= 1e-8 * np.max(np.abs(ti.P))


def test_rom26_terminal_set_is_invariant_and_admissible_on_samples(rom26_ingredients):
    d, ti, g0, g0_rhs, _ = rom26_ingredients
    ts = ti.terminal_set
    ak = d["Ad"] + d["Bd"] @ ti.K_t
    rng = np.random.default_rng(2)
    x = np.vstack([_samples_inside(ts, ak.shape[0], rng, 3000, 0.5), _lp_vertices(ts, rng, 40)])
    assert len(x) > 1000
    # X_f is long along the weakly observed fluid modes (LP vertices reach |x| ~ 1e8):
    # membership of the samples to round-off relative to |G| |x|; invariance to 1e-9 on
    # the unit rows, the bound the LP certificate gives
    scale = np.maximum(np.abs(x) @ np.abs(ts.G).T, 1.0)
    assert np.all(x @ ts.G.T - ts.g <= 1e-12 * scale), "a sample is not in X_f"
    assert np.all((x @ ak.T) @ ts.G.T - ts.g <= 1e-9), "A_K X_f is not inside X_f"
    g0_scale = np.linalg.norm(g0, axis=1)  # 1e-9 on unit rows, as above
    assert np.all(x @ g0.T - g0_rhs <= 1e-9 * g0_scale), "X_f is not inside the constraints"
