"""The controller bundle: complete, validated on load, errors name the problem."""

import numpy as np
import pytest
import scipy.sparse as sp

from rompc_core.bundle import BundleError, load_bundle, save_bundle
from rompc_core.controller_bundle import (
    FIELDS,
    META,
    load_controller_bundle,
    save_controller_bundle,
)


def _arrays():
    arrays = {name: np.ones((2, 2)) for name in FIELDS}
    arrays["fom_A"] = sp.identity(8, format="csr")
    arrays["fom_E"] = sp.identity(8, format="csr")
    return arrays


def _meta():
    return {k: 1 for k in META} | {
        "model": {"source": "cfd", "grid": [2, 2]},
        "trim": {"thrust0_N": 0.0, "moment0_Nm": 0.0},
    }


def test_round_trip_keeps_every_field(tmp_path):
    path = tmp_path / "b.npz"
    save_controller_bundle(path, _arrays(), _meta(), {"x": 1})
    b = load_controller_bundle(path)
    for name in FIELDS:
        assert name in b.arrays
    assert b.fom_A.nnz == 8
    assert b.meta["model"] == {"source": "cfd", "grid": [2, 2]}


def test_missing_field_is_refused_on_save_and_on_load(tmp_path):
    arrays = _arrays()
    del arrays["K"]
    with pytest.raises(ValueError, match="missing field.*K"):
        save_controller_bundle(tmp_path / "b.npz", arrays, _meta(), {})
    # written without the schema check: the loader names the field
    full = load_bundle_like(tmp_path, arrays)
    with pytest.raises(BundleError, match="missing field.*K"):
        load_controller_bundle(full)


def load_bundle_like(tmp_path, arrays):
    from rompc_core.bundle import Bundle

    path = tmp_path / "raw.npz"
    save_bundle(Bundle(arrays=arrays, config={}, meta=_meta() | {"schema": "controller/1"}), path)
    return path


def test_non_finite_field_is_refused(tmp_path):
    arrays = _arrays()
    arrays["L"] = np.array([[np.nan]])
    with pytest.raises(ValueError, match="field L has non-finite"):
        save_controller_bundle(tmp_path / "b.npz", arrays, _meta(), {})
    assert not (tmp_path / "b.npz").exists()


def test_other_configuration_missing_file_and_corruption_are_clear_errors(tmp_path):
    path = tmp_path / "b.npz"
    save_controller_bundle(path, _arrays(), _meta(), {"x": 1})
    b = load_controller_bundle(path)
    with pytest.raises(BundleError, match="another configuration"):
        load_controller_bundle(path, expected_config_hash="0" * 64)
    load_controller_bundle(path, expected_config_hash=b.config_hash)
    with pytest.raises(BundleError, match="not found"):
        load_controller_bundle(tmp_path / "nope.npz")
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(BundleError):
        load_controller_bundle(path)
    # the generic loader agrees
    with pytest.raises(BundleError):
        load_bundle(path)


@pytest.mark.parametrize("trim", [{}, {"thrust0_N": 1.0, "moment0_Nm": "x"}, "level"])
def test_a_bundle_without_a_numeric_trim_is_refused(tmp_path, trim):
    """The graph's commands are trim + u: a trim that is not two numbers names the field."""
    path = tmp_path / "b.npz"
    save_controller_bundle(path, _arrays(), {**_meta(), "trim": trim}, {"x": 1})
    with pytest.raises(BundleError, match=r"meta trim\.(thrust0_N|moment0_Nm) must be a finite"):
        load_controller_bundle(path)
