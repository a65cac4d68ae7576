"""The optimised gain design (offline.synthesis.gain_design) on the level-1 model.

It lowers the sum of normalised bounds from LQR's, keeps every row within the allowed
increase and the full-size A_eps stable, and fails loudly when it cannot. Its fast
loop model is the loop of ``closed_loop_responses`` to round-off. Its bundle model is a
lower bound of the exact r part, and it is exact where the LPs were solved.
"""

import dataclasses

import numpy as np
import pytest

from offline.synthesis.gain_design import (
    GainDesignError,
    KernelRealisation,
    LoopModel,
    WeightMap,
    optimise_gains,
    parameter_names,
)
from offline.synthesis.gain_stage import build_gain_stage
from offline.synthesis.settings import ControlSettings, ROMSettings, SynthesisConfig
from offline.synthesis.tightening import (
    OUTPUT_NAMES,
    KernelStepper,
    bounds_from_responses,
    closed_loop_responses,
)
from rompc_core.fluid_kernel import fluid_kernel

# a short tau keeps the LPs small; the method does not depend on it
TAU = 200
CONFIG = SynthesisConfig(rom=ROMSettings(order=8), control=ControlSettings(tau=TAU))


@pytest.fixture(scope="module")
def parts(aero_level1, rom_level1):
    cs = CONFIG.control
    kernel = fluid_kernel(rom_level1.fom, cs.substep, aero_level1.fluid_order, max_lags=5 * TAU)
    weights = WeightMap(
        rom_level1.rom,
        np.array(cs.q_rigid),
        cs.q_fluid,
        np.diag(cs.r_input),
        CONFIG.disturbance.box,
        CONFIG.noise.box,
    )
    return kernel, weights


def _boxes():
    c = CONFIG.constraints
    w = np.concatenate([CONFIG.disturbance.box, CONFIG.noise.box])
    return np.concatenate([c.state, c.input]), c.state_burn_in, c.input, w


def _exact(rom_level1, kernel, k_gain, lgain):
    cs, g = CONFIG.control, rom_level1.gains
    rom = rom_level1.rom
    original, head, u_box, w_box = _boxes()
    resp = closed_loop_responses(
        KernelStepper(kernel), rom.Ar, rom.Br, rom.Cr, k_gain, lgain, cs.substep,
        cs.substeps, TAU, steps=cs.substeps * 2 * TAU,
    )  # fmt: skip
    res = bounds_from_responses(
        resp, np.arange(8), g.Ad, g.Bd, original, head, u_box, w_box, cs.substeps, TAU,
        names=OUTPUT_NAMES, workers=1, keep_maximisers=True,
    )  # fmt: skip
    return resp, res


def test_theta_zero_is_the_lqr_design(rom_level1, parts):
    k, lgain = parts[1].gains(np.zeros(len(parameter_names())))
    np.testing.assert_array_equal(k, rom_level1.gains.K)
    np.testing.assert_array_equal(lgain, rom_level1.gains.L)
    with pytest.raises(ValueError, match="theta must be 21 finite numbers"):
        parts[1].gains(np.zeros(3))


def test_loop_model_is_the_implemented_loop_to_round_off(rom_level1, parts):
    """The realised kernel and the fused loop against ``closed_loop_responses`` with the
    kernel itself, at gains away from LQR."""
    kernel, weights = parts
    real = KernelRealisation.of(kernel)
    assert real.kernel_error <= 1e-11
    assert real.A.shape[0] < kernel.lags
    theta = np.random.default_rng(3).uniform(-0.5, 0.5, weights.size)
    theta[19:] = 0.2
    k_gain, lgain = weights.gains(theta)
    cs = CONFIG.control
    _, _, _, w_box = _boxes()
    model = LoopModel(kernel, real, rom_level1.rom, w_box, cs.substep, cs.substeps, TAU, 2 * TAU)
    coeff, omega, radius = model.responses(k_gain, lgain)
    resp, res = _exact(rom_level1, kernel, k_gain, lgain)
    ref = np.ascontiguousarray(resp.c_r[:, ::-1].transpose(2, 0, 1, 3)).reshape(8, 5, -1)
    assert np.max(np.abs(coeff - ref)) <= 1e-9 * np.max(np.abs(ref))
    np.testing.assert_allclose(omega, res.omega_part, rtol=1e-9)
    assert 0.9 < radius < 1.0  # stable, with the slow modes of the loop at 0.01 s

    # the bundle model: exact where the LPs were solved, a lower bound elsewhere
    x = res.maximisers.reshape(8, 5, -1)
    at_point = np.abs(np.einsum("osj,osj->os", coeff, x)).max(axis=1)
    np.testing.assert_allclose(at_point, res.r_part, rtol=1e-6)
    k0, l0 = rom_level1.gains.K, rom_level1.gains.L
    coeff0, _, _ = model.responses(k0, l0)
    _, res0 = _exact(rom_level1, kernel, k0, l0)
    below = np.abs(np.einsum("osj,osj->os", coeff0, x)).max(axis=1)
    assert np.all(below <= res0.r_part * (1 + 1e-9))


def test_optimised_gains_lower_the_bounds_and_keep_a_eps_stable(aero_level1, rom_level1, parts):
    kernel = parts[0]
    config = dataclasses.replace(
        CONFIG,
        control=dataclasses.replace(
            CONFIG.control, gain_design="optimised", gain_iterations=2, gain_evaluations=150
        ),
    )
    gs = build_gain_stage(aero_level1, rom_level1, config, kernel, None)
    d = gs.design
    assert d is not None and not gs.cached
    assert d.objective < d.objective_lqr - 1e-3
    assert np.all(d.bound <= 1.05 * d.bound_lqr * (1 + 1e-12))
    assert np.max(gs.a_eps_eigs.real) < 0.0
    # the bounds it reports are the exact ones of its gains
    _, res = _exact(rom_level1, kernel, d.K, d.L)
    np.testing.assert_allclose(d.bound, res.omega_part + res.r_part, rtol=1e-9)
    assert gs.gains.K is d.K and gs.gains.L is d.L
    np.testing.assert_array_equal(gs.gains.Ad, rom_level1.gains.Ad)  # the MPC's model


def test_it_fails_loudly_when_no_step_lowers_the_bound(rom_level1, parts):
    kernel, weights = parts
    g = rom_level1.gains
    original, head, u_box, w_box = _boxes()
    cs = CONFIG.control
    with pytest.raises(GainDesignError, match="found no gains that lower the tightening"):
        optimise_gains(
            weights, kernel, g.Ad, g.Bd, original, head, u_box, w_box, cs.dt, cs.substeps,
            TAU, iterations=2, evaluations=1, workers=1,
        )  # fmt: skip


def test_settings_name_the_field():
    with pytest.raises(ValueError, match="control.gain_design must be one of"):
        ControlSettings(gain_design="h2")
    with pytest.raises(ValueError, match="control.gain_max_row_increase"):
        ControlSettings(gain_max_row_increase=1.5)
    with pytest.raises(ValueError, match="control.gain_iterations"):
        ControlSettings(gain_iterations=0)
    with pytest.raises(ValueError, match="control.estimator_gust_w20_knots"):
        ControlSettings(estimator_gust_w20_knots=-1.0)
    with pytest.raises(ValueError, match="control.estimator_gust_altitude_m"):
        ControlSettings(estimator_gust_altitude_m=0.0)


def test_the_landing_configuration_file_is_a_valid_synthesis_configuration():
    """``configs/landing.yaml`` (docs/landing.md section 3.1) loads, changes only the
    control weights and the estimator's gust from the defaults, and the gust is on."""
    from pathlib import Path

    from offline.config import load_config, synthesis_config_from_dict

    data = load_config(Path(__file__).resolve().parents[1] / "configs/landing.yaml")
    assert set(data) == {"control"}
    cs = synthesis_config_from_dict(data).control
    assert cs.estimator_gust_w20_knots > 0.0
    assert cs.q_dp_z > ControlSettings().q_dp_z and cs.q_dtheta_dot > ControlSettings().q_dtheta_dot


def test_the_report_sets_the_designs_side_by_side_and_checks_the_targets(bundle_level1):
    """The three-way table and the targets, from a design whose bounds are LQR's scaled
    by known factors (the numbers are checked, not just the layout)."""
    import copy

    from offline.cli import _settling_target
    from offline.reports.tightening_report import tightening_report

    lqr = bundle_level1.meta["tightening"]
    opt = copy.deepcopy(lqr)
    opt["gain_design"] = "optimised"
    scale = np.array([1.05, 0.5, 0.5, 1.0, 0.5, 0.5, 1.0, 1.0])
    for row, f in zip(opt["rows"], scale, strict=True):
        row["difference"] *= f
    section, md = tightening_report(opt, lqr=lqr)
    norm = np.array([r["difference"] / r["original"] for r in lqr["rows"]])
    assert section["sum_normalised_difference_lqr"] == pytest.approx(norm.sum())
    assert section["sum_normalised_difference"] == pytest.approx((norm * scale).sum())
    t = section["targets"]
    assert t["sum_reduction"] == pytest.approx(1 - (norm * scale).sum() / norm.sum())
    assert t["max_row_increase"] == pytest.approx(0.05)
    assert t["met"] == (t["sum_reduction"] >= 0.40)
    assert "| dp_z |" in md and "-50.0 %" in md and "| optimised | change |" in md
    assert [r["difference"] for r in section["rows_lqr"]] == [r["difference"] for r in lqr["rows"]]

    # the settling-time target: 1.5x LQR's at most, in A and B
    sc = {k: {"converged": True, "settling_time_s": 10.0, "settling_time_lqr_s": 8.0}
          for k in ("A", "A_disturbed", "B", "B_disturbed")}  # fmt: skip
    section["targets"]["met"] = True
    _settling_target(section, sc)
    assert section["targets"]["settling_ratio"] == {"A": 1.25, "B": 1.25}
    assert section["targets"]["met"] is True
    sc["B"]["settling_time_s"] = 13.0  # 1.625x
    _settling_target(section, sc)
    assert section["targets"]["met"] is False


def test_on_the_wing_the_sections_table_1_stands_beside(bundle_level1):
    """Issue 14 item 5: a wing job's three-way table carries the 2-D section's default
    bounds as one more column (the section's own job does not)."""
    from offline.reports.section2d_reference import SECTION2D_DIFFERENCE
    from offline.reports.tightening_report import tightening_report

    lqr = bundle_level1.meta["tightening"]
    section, md = tightening_report(lqr, model="wing3d")
    assert [r["difference"] for r in section["rows_section2d"]] == [
        SECTION2D_DIFFERENCE[r["name"]] for r in lqr["rows"]
    ]
    assert "| row | original | paper | 2-D section, LQR | LQR | lqr | change |" in md
    table = md.split("### Error bounds by gain design", 1)[1]
    body = [line for line in table.splitlines() if line.startswith("| d")]
    assert len(body) == 8 and all(line.count("|") == 8 for line in body)
    total = sum(SECTION2D_DIFFERENCE[r["name"]] / r["original"] for r in lqr["rows"])
    assert f"| {total:.3f} |" in md
    plain, md2 = tightening_report(lqr)
    assert plain["rows_section2d"] is None and "2-D section" not in md2


def test_settling_time_is_where_the_run_enters_the_converged_ball_for_good(bundle_level1):
    from offline.reports.scenario_report import fly, settling_time
    from rompc_core.simulator import CONVERGENCE_BALL

    res = fly(bundle_level1, "A", "off", duration=30.0, seed=0)
    t_s = settling_time(res)
    assert t_s is not None and 0.0 < t_s < 30.0
    k = res.mpc_start + round(t_s / (res.t[1] - res.t[0]))
    assert np.all(np.abs(res.xi[k:]) <= CONVERGENCE_BALL)
    assert np.any(np.abs(res.xi[k - 1]) > CONVERGENCE_BALL)
    assert settling_time(res, ball=np.full(6, 1e-12)) is None
