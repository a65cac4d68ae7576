"""Controller stage end to end on the level-1 model: tightening, terminal set, bundle,
and scenario A flown by the reference simulator on the bundle's numbers."""

import numpy as np
import pytest

from offline.reports.scenario_report import fly, named, plan_violation
from offline.synthesis.controller_stage import build_controller_stage
from offline.synthesis.settings import ControlSettings, ROMSettings, SynthesisConfig
from rompc_core.assembly import loop_parts, scenario_from_bundle
from rompc_core.scenarios import flight_from_meta, scenario_b
from rompc_core.simulator import metrics
from rompc_core.vehicle import N_RIGID

# the paper's tau = 1000; order 8 keeps the LPs small (16 variables per step); the same
# configuration as the session fixture bundle_level1
CONFIG = SynthesisConfig(rom=ROMSettings(order=8), control=ControlSettings(tau=1000))


@pytest.fixture(scope="module")
def stage(controller_stage_level1):
    """``(cache_dir, stage)``: the session's level-1 build (CONFIG's), the first in its cache."""
    return controller_stage_level1[:2]


def test_tightened_sets_are_inside_the_original_ones_and_x_f_is_certified(stage):
    stage = stage[1]
    b = stage.bundle
    assert np.all(b.z_tight > 0) and np.all(b.z_tight < b.z_box)
    assert np.all(b.u_tight > 0) and np.all(b.u_tight < b.u_box)
    np.testing.assert_allclose(b.z_box - b.z_tight, b.error_bound[:6], rtol=1e-9, atol=1e-12)
    t = stage.tightening
    # LP certificate of invariance, to the LP solver's feasibility tolerance (1e-7)
    assert t["terminal_certificate_slack"] <= 1e-6
    for row in t["rows"]:
        assert 0.0 <= row["pct_from_disturbance"] <= 100.0
        assert row["difference"] == pytest.approx(
            row["omega_part"] + row["r_part"] + row["first_term"]
        )
        # scenario B's first term and the omega part beyond tau: in the bound, and small
        assert 0.0 < row["first_term"] < 1e-2 * row["difference"]
        assert 0.0 < row["omega_tail"] < 1e-3 * row["difference"]
        assert row["at"] == "every substep" and len(row["r_part_per_substep"]) == 5


def test_scenario_a_converges_inside_the_constraints_and_the_bounds(stage):
    """Paper V.C.1 without disturbances: converges, no original constraint violated, every
    nominal plan inside the tightened sets, observed errors below their bounds."""
    b = stage[1].bundle
    res = fly(b, "A", "off", duration=30.0, seed=0)
    m = metrics(
        res,
        constraints=named(np.concatenate([b.z_box, b.u_box])),
        bounds=named(b.error_bound),
    )
    assert m["converged"], m["final_rigid_state"]
    assert not m["violated"], m["min_margin"]
    assert plan_violation(res, b) <= 1e-7
    assert max(m["max_abs_error_over_bound"].values()) <= 1.0, m["max_abs_error_over_bound"]
    assert m["planner_failures"] == 0


def test_second_run_loads_the_cached_bundle_and_copies_it_out(
    aero_level1, rom_level1, stage, tmp_path
):
    cache, first = stage
    again = build_controller_stage(aero_level1, rom_level1, CONFIG, cache, tmp_path / "b.npz")
    assert again.cached and not first.cached
    np.testing.assert_array_equal(again.bundle.z_tight, first.bundle.z_tight)
    assert (tmp_path / "b.npz").is_file()


def test_scenario_names_are_checked(stage):
    with pytest.raises(ValueError, match="unknown scenario 'C'"):
        scenario_from_bundle(stage[1].bundle, "C")
    assert loop_parts(stage[1].bundle).planner is not None


def test_the_cache_key_changes_with_the_code_that_made_the_bundle(aero_level1, monkeypatch):
    """Editing the synthesis, control or reduction code is a new bundle (no hand-bumped
    version string): the key holds the digest of those sources."""
    from pathlib import Path

    from offline.artifacts import code_digest
    from offline.synthesis import controller_stage

    before = controller_stage.synthesis_key(aero_level1, CONFIG)
    read = Path.read_bytes

    def edited(path):
        data = read(path)
        return data + b"# edited" if path.name == "tightening.py" else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    # within a process the digest is the code it loaded: an edit while a job runs does
    # not key that job's artifacts with code that did not make them
    assert controller_stage.synthesis_key(aero_level1, CONFIG) == before
    code_digest.cache_clear()  # a new process: the edited code's digest
    assert controller_stage.synthesis_key(aero_level1, CONFIG) != before
    monkeypatch.undo()
    code_digest.cache_clear()
    assert controller_stage.synthesis_key(aero_level1, CONFIG) == before


def test_the_kernel_started_beside_the_rom_stage_is_the_stages_own(aero_level1, rom_level1):
    """``start_fluid_kernel`` (the main job starts it before the ROM stage): the same
    kernel as the stage computes itself, given only for the FOM, substep and lags it
    was started with, and not started at all when the stage's bundle is cached."""
    import dataclasses

    from offline.synthesis.controller_stage import BackgroundKernel, start_fluid_kernel
    from rompc_core.fluid_kernel import fluid_kernel

    cs = CONFIG.control
    job = start_fluid_kernel(aero_level1, CONFIG, None)
    assert isinstance(job, BackgroundKernel)
    fom, lags = rom_level1.fom, cs.substeps * cs.tau
    got = job.result(fom, cs.substep, lags)
    ref = fluid_kernel(fom, cs.substep, aero_level1.fluid_order, max_lags=lags)
    np.testing.assert_array_equal(got.f, ref.f)
    np.testing.assert_array_equal(got.sigma, ref.sigma)
    assert job.result(fom, 2.0 * cs.substep, lags) is None  # another substep
    other = dataclasses.replace(fom, A=fom.A * (1.0 + 1e-12))
    assert job.result(other, cs.substep, lags) is None  # another FOM
    # then scenario B's loads, for exactly the fluid state the stage's scenario B has
    sc = scenario_b(
        fom, rom_level1.rom.Ar, rom_level1.rom.Br, **flight_from_meta(aero_level1.aero.meta),
        order=aero_level1.fluid_order,
    )  # fmt: skip
    w0 = sc.xf0[N_RIGID:]
    free = job.free_response(got, w0)
    np.testing.assert_array_equal(free, got.free_response(w0, got.lags))
    assert np.abs(free).max() > 0.0
    assert job.free_response(got, w0 * (1.0 + 1e-12)) is None  # another state
    assert job.free_response(ref, w0) is None  # another kernel object


def test_no_kernel_is_started_for_a_cached_stage(aero_level1, rom_level1, stage, tmp_path):
    from offline.synthesis.controller_stage import start_fluid_kernel, synthesis_key

    cache = stage[0]
    assert (cache / f"controller-{synthesis_key(aero_level1, CONFIG)}.npz").is_file()
    assert start_fluid_kernel(aero_level1, CONFIG, cache) is None
    job = start_fluid_kernel(aero_level1, CONFIG, tmp_path)  # an empty cache: started
    cs = CONFIG.control
    assert job.result(rom_level1.fom, cs.substep, cs.substeps * cs.tau).lags > 10
