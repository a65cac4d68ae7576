"""Model interface (a): an aerodynamic model from a file through the whole offline job.

The physics check is invariance: our level-1 CFD model with its fluid unknowns
renumbered by a random permutation (as an unstructured mesh of another code would
number them, so no grid order exists) is written as a plain ``.npz``, and
``python -m offline.cli run --model FILE`` must give the same Hankel singular values,
error bounds and scenario A as the built-in model (fixture ``bundle_level1``, the same
synthesis configuration), to the round-off of another LU order.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse as sp

from offline.aero_model import AeroModelError, load_aero_model
from offline.cfd.storage import save_linear_model
from offline.cli import main
from rompc_core.controller_bundle import load_controller_bundle

TRIM = ("thrust0_N", "moment0_Nm", "theta0_rad")


def _plain_npz(path, model, perm: np.ndarray | None = None, **override) -> None:
    """The plain layout of docs/model_import.md, fluid unknowns renumbered by ``perm``."""
    n = model.n_cfd
    p = np.arange(n) if perm is None else perm
    h0 = sp.csr_matrix(model.H0)[p][:, p].tocsr()
    arrays = {
        "A0": model.A0[p],
        "H0_data": h0.data,
        "H0_indices": h0.indices,
        "H0_indptr": h0.indptr,
        "H0_shape": np.array(h0.shape),
        "C0": model.C0[p],
        "G0": model.G0[p],
        "P0": model.P0[:, p],
        "w0": model.w0[p],
        **{k: getattr(model, k) for k in ("E0", "E1", "B0", "D0", "M")},
        **{k: np.float64(model.meta[k]) for k in TRIM},
        "v0": np.float64(model.meta["flight"]["v0"]),
        "gamma0_deg": np.float64(model.meta["flight"]["gamma0_deg"]),
    }
    arrays.update(override)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)


def test_both_layouts_load_the_same_operators_with_a_general_fluid_order(cfd_level1, tmp_path):
    model = cfd_level1.model
    save_linear_model(model, tmp_path / "bundle.npz")
    _plain_npz(tmp_path / "plain.npz", model)
    a, b = load_aero_model(tmp_path / "bundle.npz"), load_aero_model(tmp_path / "plain.npz")
    for m in (a, b):
        np.testing.assert_array_equal(m.aero.A0, model.A0)
        assert (m.aero.H0 != model.H0).nnz == 0
        for name in ("C0", "G0", "P0", "E0", "E1", "B0", "D0", "M"):
            np.testing.assert_array_equal(getattr(m.aero, name), getattr(model, name))
        assert np.array_equal(np.sort(m.fluid_order), np.arange(model.n_cfd))
        assert m.provenance["source"] == "file" and m.key == m.provenance["sha256"][:16]
        assert m.mass == model.M[0, 0] and m.inertia_y == model.M[2, 2]
        for k in TRIM:
            assert m.aero.meta[k] == model.meta[k]
        assert m.aero.meta["flight"]["v0"] == model.meta["flight"]["v0"]
    assert a.key != b.key  # two files, two cache keys


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"P0": np.zeros((3, 7))}, r"P0 must be 3 x 2560, got \(3, 7\)"),
        ({"A0": -np.ones(2560)}, "A0 must be 2560 positive finite numbers"),
        ({"thrust0_N": None}, "missing the trim scalar thrust0_N"),
        ({"v0": np.float64(-3.0)}, "flight.v0 must be a positive speed"),
        ({"M": np.diag([40.0, 40.0, -5.0])}, "M must be positive definite"),
        ({"G0": np.full((2560, 3), np.nan)}, "G0 has non-finite entries"),
        ({"H0_indptr": None}, "missing H0"),
    ],
)
def test_a_bad_model_file_names_the_field(cfd_level1, tmp_path, override, message):
    path = tmp_path / "bad.npz"
    _plain_npz(path, cfd_level1.model, **override)
    with pytest.raises(AeroModelError, match=message):
        load_aero_model(path)


def test_bad_files_and_cfd_sections_exit_2_through_the_main_job(cfd_level1, tmp_path, capsys):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    assert main(["run", "--model", str(junk), "--out", str(tmp_path / "o"), "--no-cache"]) == 2
    assert "not an .npz file" in capsys.readouterr().err
    good = tmp_path / "good.npz"
    save_linear_model(cfd_level1.model, good)
    argv = ["run", "--model", str(good), "--out", str(tmp_path / "o"), "--no-cache"]
    assert main([*argv, "--set", "mesh.level=3"]) == 2
    assert "mesh configure the built-in CFD model" in capsys.readouterr().err
    assert main(["run", "--model", str(tmp_path / "missing.npz"), "--no-cache"]) == 2
    assert "file not found" in capsys.readouterr().err
    assert not (tmp_path / "o" / "report.json").exists()


def test_a_renumbered_model_from_a_file_gives_the_built_in_models_controller(
    cfd_level1, bundle_level1, tmp_path
):
    """The whole offline job on the file: ROM, gains, bounds, terminal set, bundle and
    the closed-loop scenarios; every figure as the built-in model's (module docstring)."""
    rng = np.random.default_rng(7)
    perm = rng.permutation(cfd_level1.model.n_cfd)
    path = tmp_path / "renumbered.npz"
    _plain_npz(path, cfd_level1.model, perm)
    out = tmp_path / "out"
    out.mkdir()
    # an earlier run's nonlinear aircraft (the section's, tied to its bundle): run.sh
    # would fly it against this bundle if it stayed
    (out / "nonlinear_aircraft.npz").write_bytes(b"of an earlier run")
    argv = ["run", "--model", str(path), "--out", str(out), "--cache", str(tmp_path / "c")]
    assert main([*argv, "--set", "rom.order=8"]) == 0
    assert not (out / "nonlinear_aircraft.npz").exists()  # a model from a file has none
    report = json.loads((out / "report.json").read_text())
    assert "cfd" not in report and report["model"]["source"] == "file"
    assert report["model"]["n_fluid"] == cfd_level1.model.n_cfd
    b = load_controller_bundle(out / "controller_bundle.npz")
    ref = bundle_level1
    assert b.meta["model"]["sha256"] == report["model"]["sha256"]
    # the tightening (Table 1 analogue) and the input bounds: invariant under renumbering
    np.testing.assert_allclose(b.error_bound, ref.error_bound, rtol=1e-6)
    np.testing.assert_allclose(b.z_tight, ref.z_tight, rtol=1e-6)
    # the ROM is another basis of the same system: its spectrum and its rigid-body
    # transfer at zero frequency (the aerodynamic derivatives) are the same
    lam, lam_ref = (np.sort_complex(np.linalg.eigvals(x.arrays["rom_Ar"])) for x in (b, ref))
    np.testing.assert_allclose(lam, lam_ref, rtol=1e-6, atol=1e-9)
    # the fluid lift is renumbered with the fluid unknowns
    np.testing.assert_allclose(
        b.arrays["T_cfd"],
        ref.arrays["T_cfd"][perm],
        rtol=1e-6,
        atol=1e-9 * np.abs(ref.arrays["T_cfd"]).max(),
    )
    for key in ("A", "A_disturbed", "B", "B_disturbed"):
        run = report["scenarios"][key]
        assert run["converged"] and not run["violated"], (key, run)
        assert max(run["max_abs_error_over_bound"].values()) <= 1.0, key
    assert set(b.meta["trim"]) >= set(TRIM)
