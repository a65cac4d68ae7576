"""colcon test of rompc_core: the core's discretisations and loop parts on a small LTI
model built here (no bundle, no ROS)."""

import numpy as np
import pytest
import scipy.linalg as sla

from rompc_core.control_law import ControlLaw
from rompc_core.draws import DRAW_MODES, box_sequence, draw_box
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.nominal import NominalROM
from rompc_core.systems import zoh

# a damped oscillator with an integrator: x = [p, v, q], u = [f], y = [p, v]
A = np.array([[0.0, 1.0, 0.0], [-4.0, -0.4, 1.0], [0.0, 0.0, -2.0]])
B = np.array([[0.0], [1.0], [0.5]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_zoh_is_the_exact_discretisation():
    phi, gam = zoh(A, B, 0.05)
    np.testing.assert_allclose(phi, sla.expm(0.05 * A), rtol=1e-13, atol=1e-15)
    # Gamma = A^-1 (Phi - I) B for an invertible A
    np.testing.assert_allclose(gam, np.linalg.solve(A, (phi - np.eye(3)) @ B), atol=1e-14)


def test_five_nominal_substeps_equal_one_0p05_s_step():
    nominal = NominalROM(A, B, dt=0.01)
    x, u = np.array([1.0, -0.5, 0.2]), np.array([0.3])
    for _ in range(5):
        x = nominal.step(x, u)
    phi, gam = zoh(A, B, 0.05)
    np.testing.assert_allclose(x, phi @ [1.0, -0.5, 0.2] + gam @ u, rtol=1e-13)


def test_the_estimator_converges_to_the_steady_state_of_a_noiseless_plant():
    # eq. (15) holds y over the step, so it is exact once the plant is steady
    lgain = np.array([[2.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    est = ReducedOrderEstimator(A, B, C, lgain, dt=0.01)
    phi, gam = zoh(A, B, 0.01)
    x, xhat, u = np.array([1.0, 0.0, 0.5]), np.zeros(3), np.array([0.3])
    for _ in range(12000):  # 120 s: the oscillator's modes (-0.2 +- 2i) have died out
        xhat = est.step(xhat, u, C @ x)
        x = phi @ x + gam @ u
    x_steady = -np.linalg.solve(A, B @ u)
    np.testing.assert_allclose(x, x_steady, atol=1e-9)
    np.testing.assert_allclose(xhat, x_steady, atol=1e-9)


def test_the_control_law_is_eq_16_and_names_a_bad_input():
    law = ControlLaw(np.array([[-1.0, -2.0, 0.0]]))
    u = law.compute(np.array([0.5]), np.array([1.0, 1.0, 0.0]), np.array([0.0, 0.5, 0.0]))
    np.testing.assert_allclose(u, [0.5 - 1.0 - 1.0])
    with pytest.raises(ValueError, match="control_law.xbar"):
        law.compute(np.array([0.5]), np.zeros(3), np.array([np.nan, 0.0, 0.0]))


@pytest.mark.parametrize("mode", DRAW_MODES)
def test_draws_stay_in_their_box(mode):
    bound = np.array([1.0, 10.0, 0.1])
    w = draw_box(np.random.default_rng(3), bound, 500, mode)
    assert w.shape == (500, 3) and np.all(np.abs(w) <= bound)
    if mode == "vertices":
        np.testing.assert_array_equal(np.abs(w), np.broadcast_to(bound, w.shape))
    with pytest.raises(ValueError, match="leaves its box"):
        box_sequence("d", np.full((4, 3), 2.0), np.random.default_rng(0), bound, 4)
