"""The ROM stage on the level-1 model: sizes, stability, BT bound, cached reduction."""

import numpy as np
import scipy.sparse.linalg as spla

from offline.reports.rom_report import rom_report
from offline.synthesis.rom_stage import build_rom_stage
from offline.synthesis.settings import ROMSettings, SynthesisConfig


def test_rom_stage_reports_a_stable_error_system_and_caches_the_reduction(aero_level1, tmp_path):
    cache = tmp_path / "cache"
    config = SynthesisConfig(rom=ROMSettings(order=12))
    stage = build_rom_stage(aero_level1, config, cache)
    section, md = rom_report(stage, tmp_path)
    assert section["n_fom"] == aero_level1.n_fluid + 6
    assert section["n_rom"] == 6 + 12
    # the BT error on the frequency grid is below its bound (up to the low-rank Gramians)
    assert section["bt_grid_error"] <= section["bt_error_bound"]
    assert section["a_eps_spectral_abscissa"] < -0.05, "A_eps must be clearly stable"
    assert not section["fom_unstable"]
    assert (tmp_path / "rom_hsv.png").stat().st_size > 0
    assert len(list(cache.glob("bt-*.npz"))) == 1
    again = build_rom_stage(aero_level1, config, cache)  # from the cache
    assert again.rom.n == stage.rom.n
    np.testing.assert_allclose(again.rom.Ar, stage.rom.Ar)
    assert "Reduced order model" in md


def test_static_correction_makes_the_rom_steady_state_exact(aero_level1):
    """With the correction, the lifted ROM steady state for any rigid-body state equals
    the FOM's, and the coupled ROM keeps the FOM's slow rigid-body eigenvalues."""
    stage = build_rom_stage(aero_level1, SynthesisConfig(rom=ROMSettings(order=8)), None)
    rom, a = stage.rom, stage.a
    rng = np.random.default_rng(3)
    xi = np.concatenate([[0.0, 0.0], rng.standard_normal(4) * [0.05, 1.0, 0.5, 0.02]])
    # FOM: fluid rows of A^f x = 0 for x = [xi, w]  ->  solve for w
    fluid = a[6:, 6:].tocsc()
    w = spla.spsolve(fluid, -(a[6:, :6] @ xi))
    # ROM: fluid rows of A^r x = 0
    xr = np.linalg.solve(rom.Ar[6:, 6:], -rom.Ar[6:, :6] @ xi)
    lifted = rom.lift(np.concatenate([xi, xr]))
    rel = np.linalg.norm(lifted[6:] - w) / np.linalg.norm(w)
    assert rel < 1e-8, f"lifted steady fluid state off by {rel:.2e}"

    def slow(eigs):  # the two slowest nonzero modes (the integrators are exactly zero)
        eigs = eigs[np.abs(eigs) > 1e-5]  # shift-invert returns the zeros as ~1e-7
        return np.sort(eigs.real)[::-1][:2]

    np.testing.assert_allclose(slow(np.linalg.eigvals(rom.Ar)), slow(stage.fom_eigs), rtol=0.05)
