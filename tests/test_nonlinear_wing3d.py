"""The nonlinear plant on the 3-D wing (issues 14 and 19): the nonlinear aircraft of the
half-span Euler model against its linearisation, the trim and the free stream as steady
states, the Newton solve and the 3-D file; on the coarsest mesh (level 0, n_CFD 1,280)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from offline.cfd3d.build import Wing3DConfig, build_wing3d_model
from offline.cfd3d.mesh import Mesh3DSpec
from offline.fom import assemble_fom
from offline.nonlinear.experiment import open_loop_convergence
from offline.nonlinear.model import nonlinear_aircraft, write_nonlinear_aircraft
from rompc_core.bundle import BundleError, bundle_schema
from rompc_core.euler.geometry3d import geometry3d_from_arrays
from rompc_core.nonlinear_file import SCHEMA_3D, load_nonlinear_aircraft, nonlinear_plant
from rompc_core.nonlinear_plant import NonlinearPlant, fom_digest


@pytest.fixture(scope="module")
def wing(tmp_path_factory):
    """(build, linear FOM, nonlinear aircraft) of the level-0 wing."""
    cache = tmp_path_factory.mktemp("cfd3d")
    build = build_wing3d_model(Wing3DConfig(mesh=Mesh3DSpec(level=0)), cache_dir=cache)
    return build, assemble_fom(build.model), nonlinear_aircraft(build)


def _plant(wing, **kw) -> NonlinearPlant:
    _, fom, aircraft = wing
    return NonlinearPlant(aircraft, fom, dt=0.01, order=aircraft.fluid_order(), **kw)


def _state(aircraft, rng, scale=1.0) -> np.ndarray:
    x = np.zeros(aircraft.n)
    x[:6] = scale * np.array([3.0, -2.0, np.radians(4.0), -1.5, 2.0, np.radians(5.0)])
    x[6:] = scale * 1e-3 * rng.standard_normal(aircraft.n_fluid)
    return x


def test_the_aircraft_is_the_3d_model_of_the_build(wing):
    build, fom, aircraft = wing
    c = aircraft.constants
    assert aircraft.dimension == 3 and aircraft.n_fluid == build.model.n_cfd == 1280
    assert (c.x_cg, c.z_cg) == (build.config.vehicle.x_cg, build.config.vehicle.z_cg)
    assert c.chord == pytest.approx(build.config.vehicle.mac, rel=1e-15)
    # E of the nonlinear model is the linear FOM's: A0 = L^3 diag(volumes)
    np.testing.assert_array_equal(aircraft.e_diagonal, fom.E.diagonal())
    np.testing.assert_array_equal(aircraft.fluid_order(), build.problem().fill_order())


def test_one_pass_residual_and_loads_equal_the_separate_ones(wing):
    _, _, aircraft = wing
    p = aircraft.problem
    rng = np.random.default_rng(3)
    w = p.to_field(aircraft.w0 * (1.0 + 1e-3 * rng.standard_normal(aircraft.n_fluid)))
    xi, xi_dot = np.array([0.1, -0.2, 0.05]), np.array([0.01, -0.02, 0.03])
    res, loads = p.residual_and_loads(w, xi, xi_dot)
    np.testing.assert_allclose(res, p.residual(w, xi, xi_dot), rtol=0, atol=1e-14)
    np.testing.assert_allclose(loads, p.loads(w, xi, xi_dot), rtol=1e-13, atol=1e-15)


def test_the_jacobian_at_trim_is_the_linear_fom(wing):
    _, fom, aircraft = wing
    j = aircraft.jacobian(np.zeros(aircraft.n), np.zeros(2))
    a = sp.csr_matrix(fom.A)
    assert abs(j - a).max() <= 1e-12 * abs(a).max()


def test_the_jacobian_anywhere_matches_finite_differences(wing):
    _, _, aircraft = wing
    rng = np.random.default_rng(5)
    x = _state(aircraft, rng)
    u = np.array([15.0, -4.0])
    j = aircraft.jacobian(x, u)
    v = _state(aircraft, rng)
    h = 1e-6
    fd = (aircraft.rhs(x + h * v, u) - aircraft.rhs(x - h * v, u)) / (2 * h)
    jv = j @ v
    for part in (slice(0, 6), slice(6, None)):
        err = np.abs(fd[part] - jv[part]).max() / np.abs(jv[part]).max()
        assert err <= 1e-6, (part, err)
    j0 = aircraft.jacobian(np.zeros(aircraft.n), np.zeros(2))
    assert abs(j - j0).max() > 1e-3 * abs(j0).max()  # far enough from trim to matter


def test_trim_and_the_free_stream_are_steady_states(wing):
    _, _, aircraft = wing
    g0 = aircraft.rhs(np.zeros(aircraft.n), np.zeros(2))
    weight = aircraft.constants.mass * aircraft.constants.gravity
    assert np.abs(g0[3:6]).max() <= 1e-6 * weight  # the trim's tolerance (offline.cfd.trim)
    plant = _plant(wing)
    plant.reset(np.zeros(aircraft.n))
    for _ in range(20):
        plant.advance(np.zeros(2))
    assert np.abs(plant.measure()).max() <= 1e-8
    assert max(plant.iterations) <= 2
    # geometric conservation on the rigidly moving 3-D mesh, through the aircraft's problem
    free = dataclasses.replace(aircraft.problem, wall="farfield")
    w = free.freestream_state()
    for xi, rate in ((np.array([0.5, -0.3, 0.2]), np.array([0.01, -0.02, 0.05])),
                     (np.zeros(3), np.array([0.0, 0.0, 0.1]))):  # fmt: skip
        assert np.abs(free.residual(w, xi, rate)).max() <= 1e-12


def test_small_perturbations_approach_the_linear_fom_quadratically(wing):
    plant = _plant(wing, tol=1e-12)
    r = open_loop_convergence(plant, eps=(0.125, 0.25, 0.5), seconds=0.3)
    assert 1.8 <= r["slope"] <= 2.2, r
    rel = np.asarray(r["max_abs_difference"]) / np.asarray(r["max_abs_linear"])
    assert rel[0] < 0.02
    assert np.all(np.diff(rel) > 0.0)


def test_the_3d_file_round_trips_and_refuses_another_fom_or_a_bad_geometry(wing, tmp_path):
    build, fom, aircraft = wing
    path = write_nonlinear_aircraft(build, fom, tmp_path)
    assert bundle_schema(path) == SCHEMA_3D
    loaded, digest = load_nonlinear_aircraft(path)
    assert digest == fom_digest(fom) and loaded.dimension == 3
    rng = np.random.default_rng(2)
    x = _state(aircraft, rng)
    np.testing.assert_array_equal(loaded.rhs(x, np.ones(2)), aircraft.rhs(x, np.ones(2)))
    plant = nonlinear_plant(path, fom, dt=0.01)
    assert plant.n == aircraft.n
    with pytest.raises(BundleError, match="another linear FOM"):
        nonlinear_plant(path, dataclasses.replace(fom, A=fom.A * 1.0000001), dt=0.01)
    g = build.mesh.geometry()
    arrays = g.arrays()
    with pytest.raises(ValueError, match="jface_area must have shape"):
        geometry3d_from_arrays({**arrays, "jface_area": arrays["kface_area"]}, g.k_tip, g.mac)
    with pytest.raises(ValueError, match="k_tip must be an integer"):
        geometry3d_from_arrays(arrays, g.shape[2] + 1, g.mac)
    with pytest.raises(ValueError, match="mac must be a positive number"):
        geometry3d_from_arrays(arrays, g.k_tip, -1.0)
