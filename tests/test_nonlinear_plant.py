"""The nonlinear plant (issue 19): the nonlinear aircraft against its linearisation, the
trim and the free stream as steady states, discrete conservation, the Newton solve and
the file that carries it to the plant. The checks that hold for any CFD model run on
both of ours (``models``): the 2-D section (level 1) and the 3-D wing (level 0,
n_CFD 1,280; its own checks in tests/test_nonlinear_wing3d.py)."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from offline.fom import assemble_fom
from offline.nonlinear.experiment import open_loop_convergence
from offline.nonlinear.model import nonlinear_aircraft, write_nonlinear_aircraft
from rompc_core.bundle import BundleError
from rompc_core.nonlinear_file import load_nonlinear_aircraft, nonlinear_plant
from rompc_core.nonlinear_plant import NonlinearPlant, NonlinearPlantError, fom_digest
from rompc_core.sparse_lu import grid_permutation


@pytest.fixture(scope="module")
def model(cfd_level1):
    """(build, linear FOM, nonlinear aircraft) of the level-1 CFD model."""
    return cfd_level1, assemble_fom(cfd_level1.model), nonlinear_aircraft(cfd_level1)


@pytest.fixture(scope="module")
def wing_model(wing3d_level0):
    """(build, linear FOM, nonlinear aircraft) of the level-0 wing."""
    return wing3d_level0, assemble_fom(wing3d_level0.model), nonlinear_aircraft(wing3d_level0)


@pytest.fixture(params=["section2d", "wing3d"])
def models(request):
    """Either CFD model's (build, linear FOM, nonlinear aircraft)."""
    return request.getfixturevalue("model" if request.param == "section2d" else "wing_model")


def _plant(model, **kw):
    build, fom, aircraft = model
    if aircraft.dimension == 2:  # the order the section's FOM is factorised in
        np.testing.assert_array_equal(
            aircraft.fluid_order(), grid_permutation(build.mesh.ni, build.mesh.nj)
        )
    return NonlinearPlant(aircraft, fom, dt=0.01, order=aircraft.fluid_order(), **kw)


def _state(aircraft, rng, scale=1.0):
    x = np.zeros(aircraft.n)
    x[:6] = scale * np.array([3.0, -2.0, np.radians(4.0), -1.5, 2.0, np.radians(5.0)])
    x[6:] = scale * 1e-3 * rng.standard_normal(aircraft.n_fluid)
    return x


def test_one_pass_residual_and_loads_equal_the_separate_ones(models):
    _, _, aircraft = models
    p = aircraft.problem
    rng = np.random.default_rng(3)
    w = p.to_field(aircraft.w0 * (1.0 + 1e-3 * rng.standard_normal(aircraft.n_fluid)))
    xi, xi_dot = np.array([0.1, -0.2, 0.05]), np.array([0.01, -0.02, 0.03])
    res, loads = p.residual_and_loads(w, xi, xi_dot)
    np.testing.assert_allclose(res, p.residual(w, xi, xi_dot), rtol=0, atol=1e-14)
    np.testing.assert_allclose(loads, p.loads(w, xi, xi_dot), rtol=1e-13, atol=1e-15)


def test_the_jacobian_at_trim_is_the_linear_fom(models):
    _, fom, aircraft = models
    j = aircraft.jacobian(np.zeros(aircraft.n), np.zeros(2))
    a = sp.csr_matrix(fom.A)
    assert abs(j - a).max() <= 1e-12 * abs(a).max()


def test_the_jacobian_anywhere_matches_finite_differences(models):
    _, _, aircraft = models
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
    # and it differs from the trim Jacobian: the state is far enough to matter
    j0 = aircraft.jacobian(np.zeros(aircraft.n), np.zeros(2))
    assert abs(j - j0).max() > 1e-3 * abs(j0).max()


def test_trim_is_a_steady_state_of_the_plant(models):
    _, _, aircraft = models
    g0 = aircraft.rhs(np.zeros(aircraft.n), np.zeros(2))
    weight = aircraft.constants.mass * aircraft.constants.gravity
    assert np.abs(g0[3:6]).max() <= 1e-6 * weight  # the trim's tolerance (offline.cfd.trim)
    plant = _plant(models)
    plant.reset(np.zeros(aircraft.n))
    for _ in range(50):
        plant.advance(np.zeros(2))
    assert np.abs(plant.measure()).max() <= 1e-8
    assert max(plant.iterations) <= 2


def test_the_free_stream_is_steady_on_the_moving_mesh(models):
    """Geometric conservation: with the wall replaced by far field the free stream stays
    a solution whatever the rigid motion (translation, rotation, rates)."""
    _, _, aircraft = models
    free = dataclasses.replace(aircraft.problem, wall="farfield")
    w = free.freestream_state()
    for xi, rate in ((np.array([0.5, -0.3, 0.2]), np.array([0.01, -0.02, 0.05])),
                     (np.zeros(3), np.array([0.0, 0.0, 0.1]))):  # fmt: skip
        res = free.residual(w, xi, rate)
        assert np.abs(res).max() <= 1e-12


def test_the_discrete_scheme_conserves_mass_and_energy(model):
    """Summed over all cells the residual telescopes to the boundary fluxes: the wall
    lets no mass through and takes energy only as the work of its pressure."""
    _, _, aircraft = model
    p = aircraft.problem
    m = p.mesh
    rng = np.random.default_rng(9)
    w = p.to_field(aircraft.w0 * (1.0 + 1e-3 * rng.standard_normal(aircraft.n_fluid)))
    xi, rate = np.array([0.0, 0.0, 0.05]), np.array([0.002, -0.003, 0.01])
    jn, jvel, _, _, _ = p._faces(xi, rate)
    qp = p._padded_primitive(w, jn[:, :, 0], jvel[:, :, 0])
    fj = p._all_jface_fluxes(qp, jn, jvel) * m.jface_length
    total = p.residual(w, xi, rate).sum(axis=(1, 2))
    boundary = fj[:, :, -1].sum(axis=1) - fj[:, :, 0].sum(axis=1)
    np.testing.assert_allclose(total, boundary, rtol=0, atol=1e-12)
    assert np.abs(fj[0, :, 0]).max() == 0.0  # no mass through the wall


def test_small_perturbations_approach_the_linear_fom_quadratically(models):
    plant = _plant(models, tol=1e-12)
    r = open_loop_convergence(plant, eps=(0.0625, 0.125, 0.25, 0.5), seconds=0.5)
    assert 1.8 <= r["slope"] <= 2.2, r
    rel = np.asarray(r["max_abs_difference"]) / np.asarray(r["max_abs_linear"])
    assert rel[0] < 0.02  # at the smallest offset the two agree closely
    assert np.all(np.diff(rel) > 0.0)  # and the relative difference grows with the offset


def test_newton_converges_with_refreshes_far_from_trim_and_refuses_what_it_cannot(models):
    _, _, aircraft = models
    rng = np.random.default_rng(11)
    x = _state(aircraft, rng, scale=0.5)
    x[6:] = 0.0
    plant = _plant(models)
    z, it = plant.step(x, np.array([10.0, 2.0]))
    resid = plant._e * (z - x) - plant.dt * aircraft.rhs(z, np.array([10.0, 2.0]))
    assert np.abs(resid).max() <= 1e-6 * np.abs(plant.dt * aircraft.rhs(x, np.zeros(2))).max()
    assert it <= plant.max_iterations
    stuck = _plant(models, max_iterations=1, refresh_after=None)
    with pytest.raises(NonlinearPlantError, match="did not converge"):
        stuck.step(x, np.array([10.0, 2.0]))


def test_the_file_round_trips_and_refuses_another_fom(models, tmp_path):
    build, fom, aircraft = models
    path = write_nonlinear_aircraft(build, fom, tmp_path)
    loaded, digest = load_nonlinear_aircraft(path)
    assert digest == fom_digest(fom)
    rng = np.random.default_rng(2)
    x = _state(aircraft, rng)
    np.testing.assert_array_equal(loaded.rhs(x, np.ones(2)), aircraft.rhs(x, np.ones(2)))
    plant = nonlinear_plant(path, fom, dt=0.01)
    assert plant.n == aircraft.n
    other = dataclasses.replace(fom, A=fom.A * 1.0000001)
    with pytest.raises(BundleError, match="another linear FOM"):
        nonlinear_plant(path, other, dt=0.01)
    with pytest.raises(ValueError, match="not diag"):
        NonlinearPlant(aircraft, dataclasses.replace(fom, E=fom.E * 2.0), dt=0.01)


def test_the_experiment_reports_each_run_and_the_sweep(bundle_level1, cfd_level1, tmp_path):
    """The ``nonlinear`` section on the level-1 bundle (scenario A only, short): the keys
    DESIGN fixes, numbers that say the linearisation error is small near trim, the
    figures."""
    from offline.nonlinear.report import nonlinear_report

    b = bundle_level1
    write_nonlinear_aircraft(cfd_level1, b.fom(), tmp_path)
    section, md = nonlinear_report(
        b, tmp_path / "nonlinear_aircraft.npz", tmp_path, duration=1.0,
        sweep_offsets=((5.0, -2.5), (10.0, -5.0)), workers=0, runs=("A",),
    )  # fmt: skip
    assert 1.8 <= section["convergence_slope"] <= 2.2
    assert section["plant_step_ms"]["median"] > 0.0
    a = section["A"]
    assert set(a["max_abs_error_over_bound"]) == set(a["max_abs_error_over_bound_linear"])
    assert not a["violated"]
    assert 0.0 < max(a["linearisation_over_tightening"].values()) < 0.1
    sweep = section["sweep"]
    assert [r["size"] for r in sweep["runs"]] == pytest.approx([0.5, 1.0])
    d = [r["worst_over_tightening"] for r in sweep["runs"]]
    assert d[1] > d[0]  # a larger offset, a larger linearisation error
    assert sweep["exhausting_size"] > 1.0
    for name in ("nonlinear_A.png", "nonlinear_convergence.png", "nonlinear_sweep.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert "| A |" in md


def test_the_command_names_a_missing_aircraft_file_and_exits_2(
    bundle_level1_file, tmp_path, capsys
):
    from offline import cli

    code = cli.main(["nonlinear", "--out", str(tmp_path), "--bundle", str(bundle_level1_file)])
    assert code == 2
    assert "nonlinear_aircraft.npz" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["nonlinear", "--out", str(tmp_path), "--sweep", "10,-5"])
    assert exc.value.code == 2
    assert "--sweep" in capsys.readouterr().err


def test_a_gust_flies_like_the_linear_gust_input_to_second_order(model):
    """Wind in the nonlinear aircraft (the aerodynamics see xi_dot - g) against the linear
    FOM's gust input Bg (rompc_core.gust): the difference shrinks with the square of the
    gust, and a calm wind is the same bits as no wind."""
    from rompc_core.plant import BackwardEulerPlant

    build, fom, _ = model
    order = grid_permutation(build.mesh.ni, build.mesh.nj)
    linear = BackwardEulerPlant(fom, dt=0.01, order=order)
    diffs, sizes = [], []
    for eps in (0.5, 1.0, 2.0):
        wind = eps * np.array([0.5, 1.0])
        plant = _plant(model, tol=1e-12)
        plant.reset(np.zeros(plant.n))
        linear.reset(np.zeros(plant.n))
        for _ in range(30):
            plant.advance(np.zeros(2), wind=wind)
            linear.advance(np.zeros(2), wind=wind)
        diffs.append(float(np.max(np.abs(plant.measure() - linear.measure()))))
        sizes.append(float(np.max(np.abs(linear.measure()))))
    slope = np.polyfit(np.log([0.5, 1.0, 2.0]), np.log(diffs), 1)[0]
    assert 1.8 <= slope <= 2.2, (slope, diffs)
    assert diffs[0] < 0.02 * sizes[0] and sizes[0] > 1e-3
    calm, still = _plant(model), _plant(model)
    calm.reset(np.zeros(calm.n))
    still.reset(np.zeros(still.n))
    calm.advance(np.array([1.0, 0.1]), wind=np.zeros(2))
    still.advance(np.array([1.0, 0.1]))
    np.testing.assert_array_equal(calm.state, still.state)
