"""The trimmed, linearised CFD model: balance, signs, exactness, linear vs nonlinear, stability."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from offline.cfd.storage import ModelFileError, load_linear_model, save_linear_model
from offline.cfd.verify import (
    fluid_eigenvalues,
    jacobian_errors,
    lift_slope,
    lift_slope_theory,
    linear_load_change,
    linear_vs_nonlinear,
)
from offline.uav import parasite_drag
from rompc_core.euler.derivatives import nondimensional_derivatives
from rompc_core.euler.jacobian import colour_cells
from rompc_core.sparse_lu import grid_permutation


def _derivs(build):
    problem = build.problem()
    w0 = build.trim_state()
    mesh = problem.mesh
    return problem, w0, nondimensional_derivatives(problem, w0, colour_cells(mesh.ni, mesh.nj))


def test_trim_balances_forces_and_moment_of_eq2(cfd_level1):
    meta = cfd_level1.model.meta
    uav, flight = cfd_level1.config.uav, cfd_level1.config.flight
    alpha0, theta0 = meta["alpha0_rad"], meta["theta0_rad"]
    t0, m0 = meta["thrust0_N"], meta["moment0_Nm"]
    assert theta0 == pytest.approx(alpha0 + flight.gamma0, abs=1e-14)
    # recompute the loads from the stored trim state, independently of the trim loop
    problem = cfd_level1.problem()
    f = problem.loads(cfd_level1.trim_state())
    sc = flight.density * flight.sound_speed**2 * uav.chord * uav.span
    fx, fz, m = f[0] * sc, f[1] * sc, f[2] * sc * uav.chord
    fx, fz = np.array([fx, fz]) + parasite_drag(uav, flight, alpha0)
    w = uav.mass * uav.gravity
    assert -t0 + w * np.sin(theta0) + fx == pytest.approx(0.0, abs=1e-6 * w)
    assert -w * np.cos(theta0) + fz == pytest.approx(0.0, abs=1e-6 * w)
    assert m0 + t0 * uav.dz_thrust + m == pytest.approx(0.0, abs=1e-9 * w * uav.chord)
    assert t0 > 0.0
    assert 0.0 < np.degrees(alpha0) < 8.0  # positive lift from a modest angle of attack


def test_steady_solution_meets_the_residual_tolerance(cfd_level1):
    assert cfd_level1.model.meta["steady_rel_residual"] <= 1e-10


def test_exact_jacobians_match_finite_differences(cfd_level1):
    problem, w0, d = _derivs(cfd_level1)
    errs = jacobian_errors(problem, w0, d, np.random.default_rng(7))
    assert errs["max"] <= 1e-6, errs


def test_nose_up_pitch_raises_lift_and_nose_down_moment_is_restoring(cfd_level1):
    problem, _, d = _derivs(cfd_level1)
    dl = linear_load_change(d, np.array([0.0, 0.0, np.radians(1.0)]))
    alpha = problem.flow.alpha
    lift = dl[1] * np.cos(alpha) - dl[0] * np.sin(alpha)
    assert lift > 0.0
    # c.g. ahead of the aerodynamic centre (x_cg = 0.22 c < 0.25 c): statically stable
    assert dl[2] < 0.0


def test_upward_plunge_rate_lowers_lift(cfd_level1):
    # climbing at p_z_dot > 0 through still air lowers the angle of attack
    _, _, d = _derivs(cfd_level1)
    lu = spla.splu(d.dF_dw.tocsc())
    dw = -lu.solve(d.dF_dxidot @ np.array([0.0, 1e-3, 0.0]))
    df = d.dL_dw @ dw + d.dL_dxidot @ np.array([0.0, 1e-3, 0.0])
    assert df[1] < 0.0


def test_more_thrust_accelerates_forward_and_pitches_nose_up(cfd_level1):
    model = cfd_level1.model
    acc = np.linalg.solve(model.M, model.B0 @ np.array([1.0, 0.0]))
    assert acc[0] < 0.0  # x points aft: forward acceleration is negative x
    assert acc[2] > 0.0  # thrust line below the c.g.
    assert np.linalg.solve(model.M, model.B0 @ np.array([0.0, 1.0]))[2] > 0.0


def test_aero_loads_do_not_depend_on_translation(cfd_level1):
    # E0 = [[0,0,0],[0,0,T0],[0,0,0]] + d f_aero / d xi: the loads are invariant to
    # where the wing is, so only the theta column can be non-zero
    model = cfd_level1.model
    np.testing.assert_allclose(model.E0[:, :2], 0.0, atol=1e-6 * model.meta["thrust0_N"])


def test_linear_model_predicts_the_nonlinear_load_change(cfd_section_level2):
    problem, w0, d = _derivs(cfd_section_level2)
    result = linear_vs_nonlinear(problem, w0, d, dtheta=np.radians(0.1))
    assert result.force_rel_err <= 0.01, result
    assert result.moment_rel_err <= 0.02, result


def test_lift_slope_matches_thin_airfoil_theory_with_corrections(cfd_section_level2):
    problem, _, d = _derivs(cfd_section_level2)
    slope = lift_slope(problem, d)
    theory = lift_slope_theory(problem.flow.mach, cfd_section_level2.config.mesh.thickness)
    assert abs(slope - theory) / theory <= 0.05, (slope, theory)


def test_fluid_subsystem_is_stable(cfd_level1):
    eigs = fluid_eigenvalues(cfd_level1.model)
    assert eigs[0].real < 0.0, eigs[:4]
    # the nested-dissection shift-invert (the report's path) finds the same modes
    mesh = cfd_level1.mesh
    ordered = fluid_eigenvalues(cfd_level1.model, order=grid_permutation(mesh.ni, mesh.nj))
    assert ordered.shape == eigs.shape
    np.testing.assert_allclose(ordered, eigs, rtol=1e-6, atol=1e-8)


def test_model_file_round_trip_and_tamper_detection(cfd_level1, tmp_path):
    path = tmp_path / "aero.npz"
    save_linear_model(cfd_level1.model, path)
    back = load_linear_model(path)
    assert (back.H0 != cfd_level1.model.H0).nnz == 0
    np.testing.assert_array_equal(back.P0, cfd_level1.model.P0)
    assert back.meta["mesh_level"] == 1
    data = dict(np.load(path))
    data["P0"] = data["P0"] * 1.0000001
    np.savez(path, **data)
    with pytest.raises(ModelFileError, match="hash mismatch"):
        load_linear_model(path)
    with pytest.raises(ModelFileError, match="not found"):
        load_linear_model(tmp_path / "missing.npz")
    data.pop("G0")
    np.savez(path, **data)
    with pytest.raises(ModelFileError, match="G0"):
        load_linear_model(path)
