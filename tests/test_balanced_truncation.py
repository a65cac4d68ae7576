"""Balanced truncation with low-rank ADI Gramians (offline/reduction/balanced_truncation.py)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from offline.reduction import (
    ADIConvergenceError,
    ShiftedSolver,
    UnstableSystemError,
    balanced_truncation,
    frequency_response,
    hinf_error_on_grid,
    lr_adi,
    lr_adi_gramians,
    lr_adi_result,
    penzl_shifts,
)
from offline.reduction.square_root import choose_order as _choose_order
from rompc_core.sparse_lu import nested_dissection
from rompc_core.systems import DescriptorSystem, SystemShapeError

# ------------------------------------------------------------------------ systems


def random_stable(n: int, rng: np.random.Generator, e_kind: str = "identity"):
    """Sparse stable (A, E): -diag + skew + small coupling; E identity/diagonal/SPD."""
    s = sp.random(n, n, density=4.0 / n, random_state=rng)
    c = sp.random(n, n, density=2.0 / n, random_state=rng)
    A = (-sp.diags(rng.uniform(1.0, 100.0, n)) + 5.0 * (s - s.T) + 0.5 * c).tocsr()
    if e_kind == "identity":
        E = sp.identity(n, format="csr")
    elif e_kind == "diagonal":
        E = sp.diags(rng.uniform(0.05, 20.0, n)).tocsr()
    elif e_kind == "spd":  # non-diagonal SPD (a perturbed mass matrix)
        r = sp.random(n, n, density=3.0 / n, random_state=rng)
        E = (r @ r.T + sp.diags(rng.uniform(0.5, 2.0, n))).tocsr()
    else:
        raise ValueError(e_kind)
    ed, ad = E.toarray(), A.toarray()
    assert np.max(sla.eigvals(ad, ed).real) < 0
    return A, E


def dense_gramian(A, E, B) -> np.ndarray:
    """Solution of A X E^T + E X A^T + B B^T = 0 via the standard form (E^{-1}A, E^{-1}B)."""
    ed = E.toarray()
    a = np.linalg.solve(ed, A.toarray())
    b = np.linalg.solve(ed, B)
    return sla.solve_continuous_lyapunov(a, -b @ b.T)


def advection_diffusion_2d(nx: int, ny: int, nu: float = 1.0, vel=(20.0, 5.0)):
    """Upwind finite volumes on a stretched grid of the unit square (Dirichlet walls):
    E = diag(cell areas), like the CFD model; 2 local heat sources, 2 local averages."""
    xs = np.linspace(0, 1, nx + 1) ** 1.5  # stretched cells, areas vary ~30x
    ys = np.linspace(0, 1, ny + 1)
    dx, dy = np.diff(xs), np.diff(ys)
    xc, yc = 0.5 * (xs[1:] + xs[:-1]), 0.5 * (ys[1:] + ys[:-1])

    def axis_ops(d: np.ndarray, v: float) -> sp.csr_matrix:
        m = d.size
        dist = np.concatenate([[d[0] / 2], 0.5 * (d[1:] + d[:-1]), [d[-1] / 2]])
        g = nu / dist  # face conductances, m + 1 faces (walls at both ends)
        main = -(g[:-1] + g[1:])
        op = sp.diags([g[1:-1], main, g[1:-1]], [-1, 0, 1], shape=(m, m)).tolil()
        # first-order upwind flux v > 0: cell i gets +v u_{i-1} - v u_i
        op += sp.diags([np.full(m - 1, v), np.full(m, -v)], [-1, 0], shape=(m, m))
        return op.tocsr()

    ax, ay = axis_ops(dx, vel[0]), axis_ops(dy, vel[1])
    area = np.outer(dx, dy).ravel()  # cell index i * ny + j
    # flux balance per cell: area * u' = (dy_j * x-fluxes) + (dx_i * y-fluxes)
    A = (sp.kron(ax, sp.diags(dy)) + sp.kron(sp.diags(dx), ay)).tocsr()
    E = sp.diags(area).tocsr()
    X, Y = np.meshgrid(xc, yc, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    src = [(X - 0.2) ** 2 + (Y - 0.5) ** 2 < 0.01, (X - 0.4) ** 2 + (Y - 0.2) ** 2 < 0.01]
    obs = [(X - 0.7) ** 2 + (Y - 0.5) ** 2 < 0.01, (X - 0.8) ** 2 + (Y - 0.8) ** 2 < 0.01]
    B = np.column_stack([area * s for s in src])
    C = np.vstack([area * o / np.sum(area * o) for o in obs])
    return DescriptorSystem(E=E, A=A, B=B, C=C)


# ---------------------------------------------------------------------- LR-ADI


@pytest.mark.parametrize("e_kind", ["identity", "diagonal", "spd"])
@pytest.mark.parametrize("shifts", [None, "penzl"])
def test_lr_adi_matches_dense_solution(e_kind, shifts):
    rng = np.random.default_rng(7)
    for n in (60, 150):
        A, E = random_stable(n, rng, e_kind)
        B = rng.standard_normal((n, 2))
        X = dense_gramian(A, E, B)
        res = lr_adi_result(A, E, B, shifts=shifts, tol=1e-12)
        Z = res.Z
        assert Z.dtype == float and Z.shape[0] == n and Z.shape[1] < n
        assert np.linalg.norm(Z @ Z.T - X) <= 1e-8 * np.linalg.norm(X)
        assert res.residual <= 1e-12
        # the residual factor is the exact Lyapunov residual (within compression)
        R = A @ (Z @ Z.T) @ E.T + E @ (Z @ Z.T) @ A.T + B @ B.T
        assert np.linalg.norm(R, 2) <= 1e-9 * np.linalg.norm(B.T @ B, 2)


def test_lr_adi_default_tolerance_and_explicit_shifts():
    rng = np.random.default_rng(3)
    A, E = random_stable(100, rng, "diagonal")
    B = rng.standard_normal((100, 1))
    X = dense_gramian(A, E, B)
    Z = lr_adi(A, E, B)  # tol = 1e-10
    assert np.linalg.norm(Z @ Z.T - X) <= 1e-8 * np.linalg.norm(X)
    for reuse in (1, None):  # single use; reuse by measured cost
        Z = lr_adi(A, E, B, shift_reuse=reuse)
        assert np.linalg.norm(Z @ Z.T - X) <= 1e-8 * np.linalg.norm(X)
    # explicit shifts (a conjugate pair and real ones) are used cyclically
    p = penzl_shifts(A, E, num=6)
    full = np.concatenate([p, np.conj(p[p.imag > 0])])
    res = lr_adi_result(A, E, B, shifts=full, tol=1e-10)
    assert np.linalg.norm(res.Z @ res.Z.T - X) <= 1e-8 * np.linalg.norm(X)
    assert set(np.round(res.shifts, 8)) <= set(np.round(p, 8))


def test_lr_adi_gramians_observability_uses_transposed_factors():
    rng = np.random.default_rng(11)
    A, E = random_stable(120, rng, "spd")
    B = rng.standard_normal((120, 2))
    C = rng.standard_normal((3, 120))
    solver = ShiftedSolver(A, E)
    gc, go = lr_adi_gramians(A, E, B, C, tol=1e-12, solver=solver)
    P = dense_gramian(A, E, B)
    Q = dense_gramian(A.T.tocsr(), E.T.tocsr(), C.T)  # A^T Q E + E^T Q A + C^T C = 0
    assert np.linalg.norm(gc.Z @ gc.Z.T - P) <= 1e-8 * np.linalg.norm(P)
    assert np.linalg.norm(go.Z @ go.Z.T - Q) <= 1e-8 * np.linalg.norm(Q)
    # lockstep: one factorisation per shift serves both equations
    n_shifts = len(set(np.round(np.concatenate([gc.shifts, go.shifts]), 10)))
    assert solver.n_factorizations <= n_shifts


def test_lr_adi_rank_deficient_rhs_and_column_compression():
    rng = np.random.default_rng(5)
    A, E = random_stable(80, rng, "diagonal")
    b = rng.standard_normal((80, 1))
    B = np.hstack([b, np.zeros((80, 1)), 2 * b])  # rank 1
    res = lr_adi_result(A, E, B, tol=1e-12)
    X = dense_gramian(A, E, B)
    assert np.linalg.norm(res.Z @ res.Z.T - X) <= 1e-8 * np.linalg.norm(X)
    assert res.columns_before_compression == res.iterations  # one column per step
    assert res.rank < res.columns_before_compression
    assert lr_adi(A, E, np.zeros((80, 2))).shape == (80, 0)


def test_shifted_solver_and_nested_dissection():
    rng = np.random.default_rng(2)
    sys = advection_diffusion_2d(30, 20)
    perm = nested_dissection(sys.A)
    assert np.array_equal(np.sort(perm), np.arange(sys.n))
    solver = ShiftedSolver(sys.A, sys.E)
    b = rng.standard_normal((sys.n, 2))
    for p in (-3.0, -50.0 + 400.0j):
        m = (sys.A + p * sys.E).toarray()
        x = solver.solve(p, b)
        assert np.allclose(m @ x, b, rtol=0, atol=1e-10 * np.abs(b).max())
        xt = solver.solve(p, b, trans=True)
        assert np.allclose(m.T @ xt, b, rtol=0, atol=1e-10 * np.abs(b).max())
    assert solver.n_factorizations == 2


def test_shifted_solver_diagonal_pivots_fall_back_to_partial_pivoting():
    """The default diagonal pivots fail on a matrix whose diagonal vanishes at the shift
    (a rotation block: no stable LU without row swaps); the backward-error check catches
    it and the solve is redone with partial pivoting, accurately."""
    rng = np.random.default_rng(5)
    n = 40
    rot = sp.kron(sp.identity(n // 2), sp.csr_matrix([[0.0, 1.0], [-1.0, 0.0]]))
    a = (rot + 1e-14 * sp.identity(n)).tocsr()
    e = sp.identity(n, format="csr")
    b = rng.standard_normal((n, 2))
    solver = ShiftedSolver(a, e)
    assert solver.pivot_threshold == 0.0
    x = solver.solve(0.0, b)  # A + 0 E = A: the diagonal is 1e-14
    assert np.allclose(a.toarray() @ x, b, rtol=0, atol=1e-12 * np.abs(b).max())
    assert solver.n_factorizations == 2  # the diagonal one, then the pivoted one


# ---------------------------------------------------------- analytic Gramians


def test_hsv_of_decoupled_diagonal_system_closed_form():
    """A = -diag(a), E = diag(e), B = diag(b), C = diag(c): hsv_i = |b_i c_i| / (2 a_i)."""
    rng = np.random.default_rng(4)
    n = 12
    a, e = rng.uniform(0.5, 50.0, n), rng.uniform(0.1, 10.0, n)
    b, c = rng.uniform(0.5, 2.0, n), rng.uniform(0.5, 2.0, n)
    sys = DescriptorSystem(E=sp.diags(e), A=sp.diags(-a), B=np.diag(b), C=np.diag(c))
    res = balanced_truncation(sys, order=n, adi_tol=1e-14)
    exact = np.sort(b * c / (2 * a))[::-1]
    assert np.allclose(res.hsv, exact, rtol=1e-9, atol=0)


def test_hsv_of_diagonal_pencil_against_cauchy_gramians():
    """A = -diag(a), E = diag(e): P_ij = (B B^T)_ij / (a_i e_j + e_i a_j), same for Q."""
    rng = np.random.default_rng(8)
    n = 80
    a, e = rng.uniform(1.0, 1e3, n), rng.uniform(0.1, 10.0, n)
    B, C = rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    den = np.outer(a, e) + np.outer(e, a)
    P, Q = (B @ B.T) / den, (C.T @ C) / den
    exact = np.sqrt(np.abs(np.sort(np.linalg.eigvals(P @ np.diag(e) @ Q @ np.diag(e)).real)))
    exact = exact[::-1]
    sys = DescriptorSystem(E=sp.diags(e), A=sp.diags(-a), B=B, C=C)
    res = balanced_truncation(sys, order=5, adi_tol=1e-13)
    k = int(np.sum(exact > 1e-7 * exact[0]))
    assert np.allclose(res.hsv[:k], exact[:k], rtol=1e-6, atol=1e-9 * exact[0])


# ------------------------------------------------------- balanced truncation


@pytest.fixture(scope="module")
def heat_bt():
    sys = advection_diffusion_2d(60, 50)  # n = 3000
    return sys, balanced_truncation(sys, tail_tol=1e-3)


def test_bt_of_2d_advection_diffusion(heat_bt):
    sys, res = heat_bt
    assert sys.n == 3000
    r = res.order
    assert 2 <= r <= 40
    assert res.reduced.n == r
    np.testing.assert_allclose(res.reduced.E.toarray(), np.eye(r))
    assert np.max(np.abs(res.W.T @ (sys.E @ res.V) - np.eye(r))) < 1e-10
    assert res.biorthogonality_error < 1e-8
    assert np.max(np.linalg.eigvals(res.reduced.A.toarray()).real) < 0
    assert res.reduced_spectral_abscissa < 0
    assert res.controllability.residual <= 1e-10 and res.observability.residual <= 1e-10
    omegas = np.logspace(-1, 5, 25)
    err = hinf_error_on_grid(sys, res.reduced, omegas)
    assert err <= res.error_bound
    assert res.error_bound == pytest.approx(2 * res.hsv[r:].sum())
    # the reduced model really approximates: error well below the gain itself
    response = frequency_response(sys, omegas)
    gain = np.max(np.linalg.svd(response, compute_uv=False))
    assert err < 1e-2 * gain
    # the full model's response, taken once, gives the same error
    assert hinf_error_on_grid(response, res.reduced, omegas) == err
    with pytest.raises(SystemShapeError, match="points"):
        hinf_error_on_grid(response[:3], res.reduced, omegas)


def test_bt_non_diagonal_e_matches_dense_balanced_truncation():
    rng = np.random.default_rng(21)
    n = 150
    A, E = random_stable(n, rng, "spd")
    B, C = rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    sys = DescriptorSystem(E=E, A=A, B=B, C=C)
    res = balanced_truncation(sys, order=8, adi_tol=1e-12)
    P = dense_gramian(A, E, B)
    Q = dense_gramian(A.T.tocsr(), E.T.tocsr(), C.T)
    ed = E.toarray()
    exact = np.sort(np.sqrt(np.abs(np.linalg.eigvals(P @ ed.T @ Q @ ed).real)))[::-1]
    assert np.allclose(res.hsv[:8], exact[:8], rtol=1e-7)
    omegas = np.logspace(-2, 4, 30)
    assert hinf_error_on_grid(sys, res.reduced, omegas) <= res.error_bound


def test_tail_tol_picks_the_documented_order(heat_bt):
    sys, res = heat_bt
    hsv = res.hsv
    tails = np.array([hsv[r:].sum() for r in range(hsv.size + 1)]) / hsv.sum()
    r = res.order  # tail_tol = 1e-3: smallest r with sum(hsv[r:]) / sum(hsv) <= 1e-3
    assert tails[r] <= 1e-3 < tails[r - 1]
    assert res.tail_ratio == pytest.approx(tails[r])
    for tol in (0.5, 1e-1, 1e-2, 1e-4):
        expect = int(np.flatnonzero(tails[1:] <= tol)[0]) + 1
        assert _choose_order(hsv, tol) == expect
    coarse = balanced_truncation(sys, tail_tol=1e-1)
    assert coarse.order == int(np.flatnonzero(tails[1:] <= 1e-1)[0]) + 1 < r
    assert balanced_truncation(sys, order=3).order == 3


def test_frequency_response_matches_dense_formula():
    rng = np.random.default_rng(9)
    sys = advection_diffusion_2d(25, 20)  # n = 500 > dense threshold: sparse path
    omegas = np.array([0.0, 1.0, 1e3])
    g = frequency_response(sys, omegas)
    assert g.shape == (3, 2, 2)
    e, a = sys.E.toarray(), sys.A.toarray()
    for k, w in enumerate(omegas):
        ref = sys.C @ np.linalg.solve(1j * w * e - a, sys.B)
        np.testing.assert_allclose(g[k], ref, rtol=1e-10, atol=1e-14)
    small = DescriptorSystem(
        E=sp.identity(3), A=sp.diags([-1.0, -2.0, -3.0]), B=rng.random(3), C=rng.random((1, 3))
    )
    g1 = frequency_response(small, [2.0])[0, 0, 0]
    ref = np.sum(small.C.ravel() * small.B.ravel() / (2j + np.array([1.0, 2.0, 3.0])))
    assert g1 == pytest.approx(ref)


# ------------------------------------------------------------------ bad input


def test_bad_arguments_raise_clear_errors(heat_bt):
    rng = np.random.default_rng(1)
    A, E = random_stable(40, rng, "diagonal")
    B = rng.standard_normal((40, 1))
    with pytest.raises(SystemShapeError, match="E must be 40 x 40"):
        lr_adi(A, sp.identity(41), B)
    with pytest.raises(SystemShapeError, match="B must have 40 rows"):
        lr_adi(A, E, rng.standard_normal((39, 1)))
    with pytest.raises(SystemShapeError, match="C must have 40 columns"):
        lr_adi_gramians(A, E, B, rng.standard_normal((1, 39)))
    with pytest.raises(ValueError, match="shifts must all have Re"):
        lr_adi(A, E, B, shifts=[-1.0, 2.0])
    with pytest.raises(ValueError, match="closed under conjugation"):
        lr_adi(A, E, B, shifts=[-1.0 + 1.0j])
    with pytest.raises(ValueError, match="tol must be positive"):
        lr_adi(A, E, B, tol=0.0)
    sys, res = heat_bt
    with pytest.raises(ValueError, match="order=.* exceeds"):
        balanced_truncation(sys, order=res.hsv.size + 1)
    with pytest.raises(ValueError, match="order must be a positive integer"):
        balanced_truncation(sys, order=0)
    with pytest.raises(ValueError, match="tail_tol must be in"):
        balanced_truncation(sys, tail_tol=1.5)
    with pytest.raises(SystemShapeError, match="reduced is 2 x 1"):
        one_input = DescriptorSystem(
            E=res.reduced.E, A=res.reduced.A, B=res.reduced.B[:, :1], C=res.reduced.C
        )
        hinf_error_on_grid(sys, one_input, [1.0])
    singular = DescriptorSystem(
        E=sp.diags([1.0, 0.0, 1.0]), A=sp.diags([-1.0, -2.0, -3.0]), B=np.ones(3), C=np.ones((1, 3))
    )
    with pytest.raises(ValueError, match="E is singular"):
        balanced_truncation(singular)
    with pytest.raises(ADIConvergenceError, match="max_iter=3"):
        lr_adi(A, E, B, max_iter=3, tol=1e-14)


@pytest.mark.parametrize("e_kind", ["identity", "diagonal"])
def test_unstable_system_is_detected(e_kind):
    rng = np.random.default_rng(13)
    n = 60
    A, E = random_stable(n, rng, e_kind)
    A = (A + sp.diags(np.r_[np.full(3, 150.0), np.zeros(n - 3)]) @ E).tocsr()  # unstable
    assert np.max(sla.eigvals(A.toarray(), E.toarray()).real) > 0
    B = rng.standard_normal((n, 2))
    with pytest.raises(UnstableSystemError, match="stable"):
        lr_adi(A, E, B)
    sys = DescriptorSystem(E=E, A=A, B=B, C=rng.standard_normal((1, n)))
    with pytest.raises(UnstableSystemError):
        balanced_truncation(sys)
