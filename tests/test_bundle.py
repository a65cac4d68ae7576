"""Bundle: atomic, versioned, validated (version, missing field, hash, configuration)."""

import json

import numpy as np
import pytest
import scipy.sparse as sp

from rompc_core.bundle import Bundle, BundleError, load_bundle, save_bundle


@pytest.fixture
def bundle():
    return Bundle(
        arrays={
            "A": sp.random(50, 50, density=0.1, random_state=1, format="csr"),
            "K": np.arange(6.0).reshape(2, 3),
        },
        config={"mesh": {"level": 2}, "controller": {"horizon": 20}},
        meta={"n_rom": 26},
    )


def test_round_trip_is_exact(bundle, tmp_path):
    path = tmp_path / "b.npz"
    save_bundle(bundle, path)
    back = load_bundle(path, required=("A", "K"), expected_config_hash=bundle.config_hash)
    assert (back["A"] != bundle.arrays["A"]).nnz == 0
    np.testing.assert_array_equal(back["K"], bundle.arrays["K"])
    assert back.meta == {"n_rom": 26} and back.config == bundle.config
    assert not list(tmp_path.glob("*.part"))


def test_validation_names_what_is_wrong(bundle, tmp_path):
    path = tmp_path / "b.npz"
    save_bundle(bundle, path)
    with pytest.raises(BundleError, match="missing field.*L"):
        load_bundle(path, required=("K", "L"))
    with pytest.raises(BundleError, match="another configuration"):
        load_bundle(path, expected_config_hash="0" * 64)
    with pytest.raises(BundleError, match="not found"):
        load_bundle(tmp_path / "nope.npz")
    data = dict(np.load(path))
    data["K"] = data["K"] + 1.0
    np.savez(path, **data)
    with pytest.raises(BundleError, match="hash mismatch in field 'K'"):
        load_bundle(path)
    header = json.loads(str(data["__header__"]))
    header["version"] = 99
    data["__header__"] = np.array(json.dumps(header))
    np.savez(path, **data)
    with pytest.raises(BundleError, match="version 99"):
        load_bundle(path)
    path.write_bytes(b"not a zip")
    with pytest.raises(BundleError, match="not a readable bundle"):
        load_bundle(path)


def test_a_write_that_fails_half_way_leaves_no_file(bundle, tmp_path, monkeypatch):
    def broken_savez(f, **arrays):
        f.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr("rompc_core.bundle.np.savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        save_bundle(bundle, tmp_path / "b.npz")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda h: h.pop("sha256"), "header has no 'sha256' dict"),
        (lambda h: h.update(kinds=["A"]), "header has no 'kinds' dict"),
        (lambda h: h.update(kinds={"A": "coo"}), r"unknown field kind\(s\) \['coo'\]"),
        (lambda h: h.update(kinds={"Z": "dense"}), "field 'Z' is damaged"),
    ],
    ids=["no-sha256", "kinds-not-a-dict", "unknown-kind", "missing-array"],
)
def test_a_damaged_header_is_a_bundle_error_naming_the_field(bundle, tmp_path, damage, message):
    """A header written by other code (or damaged) never escapes as a KeyError."""
    path = tmp_path / "b.npz"
    save_bundle(bundle, path)
    with np.load(path, allow_pickle=False) as z:
        flat = {k: z[k] for k in z.files}
    header = json.loads(str(flat.pop("__header__")))
    damage(header)
    np.savez(path, __header__=np.array(json.dumps(header)), **flat)
    with pytest.raises(BundleError, match=message):
        load_bundle(path)
