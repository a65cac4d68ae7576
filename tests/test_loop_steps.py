"""Run-time steps of eqs. (12), (15), (16): the fast paths give the reference algebra and
still refuse bad input, naming the field."""

import pickle

import numpy as np
import pytest

from rompc_core.control_law import ControlLaw
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.nominal import NominalROM

N, M, P = 7, 2, 3


@pytest.fixture(scope="module")
def parts():
    rng = np.random.default_rng(41)
    a = rng.standard_normal((N, N)) - 3.0 * np.eye(N)
    b = rng.standard_normal((N, M))
    c = rng.standard_normal((P, N))
    lgain = 0.3 * rng.standard_normal((N, P))
    k = rng.standard_normal((M, N))
    return (
        ReducedOrderEstimator(a, b, c, lgain, dt=0.01),
        NominalROM(a, b, dt=0.01),
        ControlLaw(k),
        rng,
    )


def test_steps_equal_the_reference_products_for_arrays_lists_and_ints(parts):
    est, nom, law, rng = parts
    for _ in range(20):
        x, xb = rng.standard_normal(N), rng.standard_normal(N)
        u, y = rng.standard_normal(M), rng.standard_normal(P)
        ref_est = est.phi @ x + est.gamma_u @ u + est.gamma_y @ y
        ref_nom = nom.phi @ xb + nom.gamma @ u
        ref_u = u + law.k @ (x - xb)
        # stacked products: the same sums in another order, so equal to round-off (1e-14
        # of the terms' size; the entries here are O(1))
        np.testing.assert_allclose(est.step(x, u, y), ref_est, rtol=0, atol=1e-14)
        np.testing.assert_allclose(nom.step(xb, u), ref_nom, rtol=0, atol=1e-14)
        np.testing.assert_allclose(law.compute(u, x, xb), ref_u, rtol=0, atol=1e-14)
        # the converting path (lists, pickled arrays) gives the same numbers
        np.testing.assert_array_equal(est.step(list(x), list(u), list(y)), est.step(x, u, y))
        np.testing.assert_array_equal(nom.step(pickle.loads(pickle.dumps(xb)), u), nom.step(xb, u))
        np.testing.assert_array_equal(law.compute(list(u), list(x), xb), law.compute(u, x, xb))
    ints = np.arange(N)
    np.testing.assert_allclose(
        est.step(ints, np.ones(M, int), np.zeros(P, int)),
        est.phi @ ints + est.gamma_u @ np.ones(M),
        atol=1e-13,
    )


@pytest.mark.parametrize("field", ["xhat", "u", "y"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_estimator_refuses_non_finite_input_naming_the_field(parts, field, bad):
    est = parts[0]
    args = {"xhat": np.zeros(N), "u": np.zeros(M), "y": np.zeros(P)}
    args[field][-1] = bad
    with pytest.raises(ValueError, match=f"estimator.{field} has non-finite"):
        est.step(args["xhat"], args["u"], args["y"])


@pytest.mark.filterwarnings("ignore:invalid value encountered in subtract:RuntimeWarning")
@pytest.mark.parametrize("field", ["ubar", "xhat", "xbar"])
def test_control_law_refuses_non_finite_input_naming_the_field(parts, field):
    law = parts[2]
    args = {"ubar": np.zeros(M), "xhat": np.zeros(N), "xbar": np.zeros(N)}
    args[field][0] = np.nan
    with pytest.raises(ValueError, match=f"control_law.{field} has non-finite"):
        law.compute(args["ubar"], args["xhat"], args["xbar"])
    # the same infinity in both states cancels to NaN in x_hat - x_bar: still refused
    if field != "ubar":
        inf = np.full(N, np.inf)
        with pytest.raises(ValueError, match="control_law.xhat has non-finite"):
            law.feedback(inf, inf)


@pytest.mark.parametrize("field", ["xbar", "ubar"])
def test_nominal_refuses_non_finite_input_naming_the_field(parts, field):
    nom = parts[1]
    args = {"xbar": np.zeros(N), "ubar": np.zeros(M)}
    args[field][0] = np.inf
    with pytest.raises(ValueError, match=f"nominal.{field} has non-finite"):
        nom.step(args["xbar"], args["ubar"])


def test_wrong_shapes_and_types_are_refused(parts):
    est, nom, law, _ = parts
    with pytest.raises(ValueError, match="estimator.xhat must be a vector of length 7"):
        est.step(np.zeros((N, 1)), np.zeros(M), np.zeros(P))
    with pytest.raises(ValueError, match="estimator.u must be a vector of length 2"):
        est.step(np.zeros(N), 0.0, np.zeros(P))  # a scalar would broadcast: refused
    with pytest.raises(ValueError, match="estimator.y must be a vector of length 3"):
        est.step(np.zeros(N), np.zeros(M), np.zeros(P + 1))
    with pytest.raises(ValueError, match="nominal.ubar must be a vector of length 2"):
        nom.step(np.zeros(N), np.zeros(M, dtype=np.float32)[:1])
    with pytest.raises(ValueError, match="control_law.xbar must be a vector of length 7"):
        law.compute(np.zeros(M), np.zeros(N), np.zeros(N - 1))
    with pytest.raises(ValueError, match="could not convert"):
        law.compute(np.array(["a", "b"]), np.zeros(N), np.zeros(N))
