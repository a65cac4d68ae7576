"""The 3-D wing's CFD stage (issue 14): trim on the glideslope, exact derivatives, the
linear model against the nonlinear one, and a stable fluid subsystem; on the coarsest
mesh (level 0, n_CFD 1,280) so that every piece runs in seconds."""

from __future__ import annotations

import numpy as np
import pytest

from offline.aero_model import model_from_wing3d
from offline.cfd.verify import fluid_eigenvalues, jacobian_errors, linear_vs_nonlinear
from offline.cfd3d.build import Wing3DConfig, build_wing3d_model
from offline.cfd3d.mesh import Mesh3DSpec
from rompc_core.euler.derivatives3d import nondimensional_derivatives_3d
from rompc_core.sparse_lu import OrderedLU


@pytest.fixture(scope="module")
def build0(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cfd3d")
    return build_wing3d_model(Wing3DConfig(mesh=Mesh3DSpec(level=0)), cache_dir=cache), cache


def test_trim_balances_the_glideslope_and_the_stage_is_cached(build0):
    build, cache = build0
    meta = build.model.meta
    wing, flight = build.config.vehicle, build.config.flight
    weight = wing.mass * wing.gravity
    fx, fz, moment = meta["aero_loads"]
    theta0, alpha0 = meta["theta0_rad"], meta["alpha0_rad"]
    assert theta0 == pytest.approx(alpha0 + flight.gamma0, abs=1e-12)
    assert fz == pytest.approx(weight * np.cos(theta0), rel=1e-9)
    assert meta["thrust0_N"] == pytest.approx(weight * np.sin(theta0) + fx, rel=1e-12)
    dz = wing.z_cg - wing.z_thrust
    assert meta["moment0_Nm"] == pytest.approx(-(meta["thrust0_N"] * dz + moment), rel=1e-12)
    assert 0.5 < np.degrees(alpha0) < 4.0  # CL0 = 0.17 on a wing of slope about 4.5 / rad
    again = build_wing3d_model(build.config, cache_dir=cache)
    assert again.cached
    np.testing.assert_array_equal(again.model.H0.toarray(), build.model.H0.toarray())


def test_derivatives_are_exact_and_the_linear_model_predicts_a_pitch_step(build0):
    build, _ = build0
    problem = build.problem()
    w0 = build.trim_state()
    d = nondimensional_derivatives_3d(problem, w0)
    errors = jacobian_errors(problem, w0, d, np.random.default_rng(0))
    assert errors["max"] <= 1e-6, errors
    lu = OrderedLU(d.dF_dw, problem.fill_order())
    check = linear_vs_nonlinear(problem, w0, d, lu=lu)
    assert check.force_rel_err <= 0.01
    # the wing is near neutral stability (its moment change is 1 % of the lift change
    # times the MAC), so the moment is compared on the scale of the lift change x MAC
    lift_change = np.linalg.norm(check.nonlinear[:2])
    mac = 1.0  # the solver's unit of length
    assert abs(check.linear[2] - check.nonlinear[2]) <= 0.01 * lift_change * mac
    assert check.nonlinear[1] > 0.0  # nose up: more lift


def test_the_fluid_subsystem_is_stable_and_the_model_plugs_into_the_interface(build0):
    build, _ = build0
    model = model_from_wing3d(build)
    assert model.n_fluid == 1280 and model.provenance["source"] == "cfd3d"
    assert sorted(model.fluid_order) == list(range(model.n_fluid))
    eigs = fluid_eigenvalues(build.model, order=model.fluid_order)
    assert eigs.real.max() < 0.0


def test_wing_characteristics_are_consistent(build0):
    """The aerodynamic centre does not depend on the moment reference, and the span
    loading (face loads differentiated by a complex step) integrates to the lift slope
    of the summed load derivatives (a second code path)."""
    from offline.cfd3d.verify import wing_characteristics
    from offline.wing3d.vehicle import equivalent_planform
    from rompc_core.euler.residual3d import EulerResidual3D

    build, _ = build0
    plan = equivalent_planform(build.config.vehicle)
    w0 = build.trim_state()
    base = build.problem()
    out = []
    for dx in (0.0, 0.2):
        problem = EulerResidual3D(
            base.mesh,
            base.flow,
            np.array([build.config.vehicle.x_cg + dx, build.config.vehicle.z_cg]),
            base.options,
        )
        d = nondimensional_derivatives_3d(problem, w0)
        out.append(wing_characteristics(problem, w0, d, plan))
    assert out[0].x_ac == pytest.approx(out[1].x_ac, rel=1e-9)
    assert out[1].static_margin == pytest.approx(out[0].static_margin - 0.2 / base.length)
    c = out[0]
    widths = np.diff(base.mesh.y_stations[: base.k_tip + 1]) / plan.semispan
    assert float(np.sum(c.span_loading * widths)) == pytest.approx(1.0, rel=1e-10)
    assert 3.5 < c.cl_alpha < 6.0  # a finite wing of aspect ratio 10.5: below 2 pi
    assert np.all(c.span_loading > 0.0)


def test_induced_drag_factor_from_the_span_loading_matches_the_panel_method(build0):
    """``e`` from the Trefftz-plane drag of the Euler span loading (5 layers at level
    0) against the thick-wing panel method's wake circulation (48 x (12 + 4) panels):
    measured 0.972 against 0.984 (1.2 %; level 1 0.982 against 0.987 at 96 x (24 + 8)),
    within 3 %; both below the thin lattice's 0.991 (the thick root carries more of the
    load), and ``K = 1 / (pi A e)``."""
    from offline.cfd3d import panel_method
    from offline.cfd3d.verify import wing_characteristics
    from offline.theory import vortex_lattice
    from offline.wing3d.vehicle import equivalent_planform

    build, _ = build0
    plan = equivalent_planform(build.config.vehicle)
    problem, w0 = build.problem(), build.trim_state()
    c = wing_characteristics(problem, w0, nondimensional_derivatives_3d(problem, w0), plan)
    mach = build.config.flight.mach
    panel = panel_method.solve_wing(
        half=build.mesh.wing, grid=panel_method.PanelGrid(48, 12, 4), mach=mach
    )
    thin = vortex_lattice.solve(plan, n_chord=16, n_span=64, mach=mach).span_efficiency
    assert abs(c.span_efficiency / panel.span_efficiency - 1.0) < 0.03
    assert c.span_efficiency < thin and panel.span_efficiency < thin
    assert c.induced_drag_factor == pytest.approx(
        1.0 / (np.pi * plan.aspect_ratio * c.span_efficiency), rel=1e-12
    )


def test_the_report_section_carries_the_checks_with_their_requirements(build0, tmp_path):
    """The main job's ``cfd`` section on the wing (level 0 here): every check of issue 14
    that the job affords, within its requirement, and the Markdown rows for them."""
    from offline.reports.wing3d_report import wing3d_report

    build, _ = build0
    section, text = wing3d_report(build, tmp_path)
    assert section["model"] == "wing3d" and section["n_cfd"] == 1280
    assert section["freestream_residual"] <= 1e-12
    assert section["jacobian_rel_err"] <= 1e-6
    assert section["linear_vs_nonlinear_rel_err"] <= 0.01
    assert section["lift_slope_rel_err"] <= 0.10
    assert section["induced_drag_factor_rel_err"] <= 0.03
    for row in ("free-stream preservation", "induced drag factor", "span loading vs"):
        assert row in text
    # the committed three-level study (docs/benchmarks/cfd3d_convergence.json) is quoted
    # for this mesh family, and its Richardson lift slope meets issue 14's 5 %
    conv = section["mesh_convergence"]
    assert [r["level"] for r in conv["levels"]] == [0, 1, 2]
    assert conv["levels"][0]["n_cfd"] == section["n_cfd"]
    assert section["lift_slope_extrapolated_rel_err"] <= 0.05
    assert "Richardson: CL_alpha ->" in text
    for name in ("wing3d_mesh.png", "wing3d_cp.png", "wing3d_span_loading.png"):
        assert name in section["figures"] and f"]({name})" in text
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_wall_pressure_coefficient_integrates_to_the_loads(build0):
    """Fig. 10's Cp is the pressure the loads integrate: ``-Cp q n S`` summed over the
    wall faces gives the half span's axial and normal force, the suction peak sits on the
    upper surface at positive alpha, and no face exceeds the stagnation pressure."""
    build, _ = build0
    problem = build.problem()
    w0 = build.trim_state()
    centres, cp = problem.wall_pressure_coefficient(w0)
    ni, kt = cp.shape
    assert centres.shape == (3, ni, kt) and np.all(np.isfinite(cp))
    faces = problem.wall_face_loads(w0)
    q = 0.5 * problem.flow.mach**2
    # the wall's j-face area vectors point +j, out of the body into the fluid
    area = build.mesh.jface_area[:, :, 0, :kt] / problem.length**2
    fx = -(cp * q * area[0]).sum()
    fz = -(cp * q * area[2]).sum()
    np.testing.assert_allclose([fx, fz], faces[:2].sum(axis=(1, 2)), rtol=1e-10)
    upper = centres[2] > 0.0
    assert cp[upper].min() < cp[~upper].min()
    # no face exceeds the isentropic stagnation pressure (8 cells around on level 0 put
    # no face centre on the stagnation line, so Cp max is well below it)
    m2, g = problem.flow.mach**2, problem.gamma
    cp_stagnation = 2.0 / (g * m2) * ((1.0 + 0.5 * (g - 1.0) * m2) ** (g / (g - 1.0)) - 1.0)
    assert 0.3 < cp.max() <= cp_stagnation + 1e-3


def test_a_committed_study_of_other_meshes_is_not_quoted(build0, tmp_path):
    """The report quotes the convergence study only for its own mesh family: a study at
    another far field, or a missing file, gives None (and the report says so)."""
    import json

    from offline.reports.wing3d_report import CONVERGENCE_RESULT, committed_convergence

    build, _ = build0
    assert committed_convergence(build, tmp_path / "missing.json") is None
    result = json.loads(CONVERGENCE_RESULT.read_text())
    assert committed_convergence(build) is not None
    for row in result["levels"]:
        row["farfield_mac"] = 30.0
    other = tmp_path / "other.json"
    other.write_text(json.dumps(result))
    assert committed_convergence(build, other) is None
