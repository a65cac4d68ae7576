"""Backward-Euler plant: exact for a scalar system, bordered solve equals the plain one."""

import numpy as np
import pytest
import scipy.sparse as sp

from offline.fom import assemble_fom
from rompc_core.plant import BackwardEulerPlant, ConvolutionPlant
from rompc_core.sparse_lu import grid_permutation
from rompc_core.systems import DescriptorSystem


def test_scalar_backward_euler_recursion():
    sys = DescriptorSystem(E=sp.eye(1) * 2.0, A=sp.eye(1) * -3.0, B=[[1.0]], C=[[1.0]], Bw=[[0.5]])
    plant = BackwardEulerPlant(sys, dt=0.1)
    x = plant.step(np.array([1.0]), np.array([2.0]), np.array([4.0]))
    # (2 + 0.3) x+ = 2 * 1 + 0.1 * (2 + 0.5 * 4)
    assert x[0] == pytest.approx((2.0 + 0.4) / 2.3, rel=1e-15)


def test_fom_plant_with_bordered_solver_matches_the_plain_sparse_solve(cfd_level1):
    fom = assemble_fom(cfd_level1.model)
    mesh = cfd_level1.mesh
    fast = BackwardEulerPlant(fom, 0.01, order=grid_permutation(mesh.ni, mesh.nj))
    plain = BackwardEulerPlant(fom, 0.01)
    rng = np.random.default_rng(2)
    x = np.zeros(fom.n)
    x[:6] = rng.standard_normal(6) * 0.1
    xa, xb = x.copy(), x.copy()
    for _ in range(20):
        u, d = rng.standard_normal(2), rng.standard_normal(3)
        xa, xb = fast.step(xa, u, d), plain.step(xb, u, d)
    assert np.max(np.abs(xa - xb)) <= 1e-9 * np.max(np.abs(xb))
    # the rigid-body equations hold: M v+ = M v + h (E0 xi+ + E1 v+ + P0 w+ + B0 u + d)
    m = cfd_level1.model
    x0 = np.zeros(fom.n)
    u, d = np.array([10.0, -2.0]), np.array([0.5, 1.0, 0.1])
    x1 = fast.step(x0, u, d)
    lhs = m.M @ x1[3:6]
    rhs = 0.01 * (m.E0 @ x1[:3] + m.E1 @ x1[3:6] + m.P0 @ x1[6:] + m.B0 @ u + d)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-12)


def test_bad_step_is_refused():
    sys = DescriptorSystem(E=sp.eye(1), A=-sp.eye(1), B=[[1.0]], C=[[1.0]])
    with pytest.raises(ValueError, match="plant.dt"):
        BackwardEulerPlant(sys, dt=0.0)


def test_convolution_plant_equals_backward_euler_to_round_off(cfd_level1):
    """The kernel form of the backward-Euler step (rompc_core.fluid_kernel) flies
    the same trajectory as the sparse-LU plant, including an initial fluid state."""
    fom = assemble_fom(cfd_level1.model)
    order = grid_permutation(cfd_level1.mesh.ni, cfd_level1.mesh.nj)
    ref = BackwardEulerPlant(fom, dt=0.01, order=order)
    conv = ConvolutionPlant(fom, dt=0.01, order=order)
    rng = np.random.default_rng(11)
    x0 = np.zeros(fom.n)
    x0[:6] = [3.0, -2.0, 0.02, 0.5, -0.3, 0.01]
    x0[6:] = 1e-3 * rng.standard_normal(fom.n - 6)
    ref.reset(x0)
    conv.reset(x0)
    worst = 0.0
    for _ in range(400):
        u, d = rng.uniform(-20, 20, 2), rng.uniform(-1, 1, 3)
        ref.advance(u, d)
        conv.advance(u, d)
        a, b = ref.measure(), conv.measure()
        worst = max(worst, float(np.max(np.abs(a - b) / (np.abs(a) + 1e-3))))
    assert conv.kernel.lags > 50
    assert worst < 1e-9, f"relative difference {worst:.2e}"


def test_prebuilt_factorisation_is_used_and_checked():
    """``lu=``: any factorisation of E - dt A with ``solve`` (how bench.plant_step compares
    solvers) gives the same step; an object without ``solve`` is refused."""
    import scipy.sparse.linalg as spla

    rng = np.random.default_rng(3)
    a = sp.csr_matrix(rng.standard_normal((5, 5)) - 4.0 * np.eye(5))
    e = sp.eye(5, format="csr")
    sys = DescriptorSystem(E=e, A=a, B=rng.standard_normal((5, 2)), C=np.eye(5))
    own = BackwardEulerPlant(sys, dt=0.05)
    given = BackwardEulerPlant(sys, dt=0.05, lu=spla.splu(sp.csc_matrix(e - 0.05 * a), "NATURAL"))
    x, u = rng.standard_normal(5), rng.standard_normal(2)
    np.testing.assert_allclose(given.step(x, u), own.step(x, u), rtol=1e-13, atol=1e-15)
    with pytest.raises(ValueError, match="plant.lu must have a solve"):
        BackwardEulerPlant(sys, dt=0.05, lu=object())
