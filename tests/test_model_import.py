"""Importing a user's descriptor system: formats, sign convention, singular E."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.io as sio
import scipy.sparse as sp

from offline.model_import import (
    ModelImportError,
    algebraic_structure,
    is_index_one,
    load_descriptor_system,
    save_descriptor_npz,
    split_algebraic,
)
from offline.model_import.examples import heat_plate, tubular_reactor
from offline.reduction import transfer_function
from rompc_core.systems import DescriptorSystem

S_POINTS = (0.3j, 1.0 + 2.0j, 10.0j, -0.5 + 0.1j, 0.05)


def _model(rng: np.random.Generator, n: int = 9, m: int = 2, p: int = 3, q: int = 1) -> dict:
    """A small system with a non-diagonal (non-symmetric) sparse E."""
    E = sp.random(n, n, density=0.3, random_state=rng) + 4.0 * sp.identity(n)
    A = sp.random(n, n, density=0.4, random_state=rng) - 3.0 * sp.identity(n)
    assert abs(E - sp.diags(E.diagonal())).sum() > 0  # really non-diagonal
    return {
        "E": sp.csc_matrix(E),
        "A": sp.csc_matrix(A),
        "B": rng.standard_normal((n, m)),
        "C": rng.standard_normal((p, n)),
        "D": rng.standard_normal((p, m)),
        "Bw": rng.standard_normal((n, q)),
    }


def _assert_same(sys: DescriptorSystem, ref: dict, sign: float = 1.0) -> None:
    np.testing.assert_allclose(sys.E.toarray(), _dense(ref["E"]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(sys.A.toarray(), sign * _dense(ref["A"]), rtol=0, atol=1e-14)
    for name in ("B", "C", "D", "Bw"):
        if name in ref:
            np.testing.assert_allclose(getattr(sys, name), _dense(ref[name]), atol=1e-14)


def _dense(mat) -> np.ndarray:
    return mat.toarray() if sp.issparse(mat) else np.asarray(mat)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# ----------------------------------------------------------------------------- .mat


def test_mat_top_level_variables_case_insensitive(tmp_path):
    ref = _model(np.random.default_rng(0))
    path = tmp_path / "model.mat"
    sio.savemat(path, {"e": ref["E"], "A": ref["A"], "b": ref["B"], "C": ref["C"],
                       "d": ref["D"], "BW": ref["Bw"]})  # fmt: skip
    sys = load_descriptor_system(path)
    _assert_same(sys, ref)
    assert (sys.n, sys.m, sys.p, sys.n_disturbances) == (9, 2, 3, 1)


def test_mat_suitesparse_problem_aux_layout_and_minus_sign(tmp_path):
    rng = np.random.default_rng(1)
    ref = _model(rng, n=7, m=1, p=2)
    del ref["D"], ref["Bw"]
    path = tmp_path / "rail_like.mat"
    problem = {
        "title": "heat transfer benchmark",
        "A": ref["A"],  # stored for E x' = -A x + B u
        "name": "Oberwolfach/rail_like",
        "id": 1234.0,
        "kind": "model reduction problem",
        "b": np.ones((7, 1)),  # the collection's right-hand side: not B
        "aux": {"E": ref["E"], "B": sp.csc_matrix(ref["B"]), "C": ref["C"]},
    }
    sio.savemat(path, {"Problem": problem})
    # what loadmat gives back is a 1 x 1 struct holding a 1 x 1 struct, like MATLAB's files
    raw = sio.loadmat(path)["Problem"]
    assert raw.shape == (1, 1) and {"A", "aux", "b"} <= set(raw.dtype.names)
    assert raw[0, 0]["aux"].shape == (1, 1) and set(raw[0, 0]["aux"].dtype.names) == {"E", "B", "C"}

    plus = load_descriptor_system(path)
    minus = load_descriptor_system(path, sign="-")
    _assert_same(plus, ref)
    _assert_same(minus, ref, sign=-1.0)
    np.testing.assert_array_equal(minus.D, np.zeros((2, 1)))


def test_mat_problem_without_aux_is_explained(tmp_path):
    path = tmp_path / "plain.mat"
    sio.savemat(path, {"Problem": {"A": sp.identity(3, format="csc"), "title": "x"}})
    with pytest.raises(ModelImportError, match="aux"):
        load_descriptor_system(path)


def test_mat_v73_file_gives_clear_error(tmp_path):
    path = tmp_path / "big.mat"
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 "
    header += b"HDF5 schema 1.00 ."
    path.write_bytes(header.ljust(128, b" ") + bytes(range(256)) * 4)
    with pytest.raises(ModelImportError, match="v7.3") as err:
        load_descriptor_system(path)
    assert "-v7" in str(err.value) and ".npz" in str(err.value)


def test_mat_junk_file_gives_clear_error(tmp_path):
    path = tmp_path / "junk.mat"
    path.write_bytes(b"not a mat file at all" * 20)
    with pytest.raises(ModelImportError, match="MAT-file"):
        load_descriptor_system(path)


def test_mat_with_a_broken_compressed_stream_gives_clear_error(tmp_path):
    # a v7 MAT-file whose zlib stream is damaged (a bad copy, a cut download): before,
    # a raw zlib.error escaped the loader
    path = tmp_path / "broken.mat"
    n = 60
    sio.savemat(path, {"A": -np.eye(n), "B": np.ones((n, 1)), "C": np.ones((1, n))},
                do_compression=True)  # fmt: skip
    data = bytearray(path.read_bytes())
    for i in range(160, 200):  # inside the first compressed element, after its tag
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))
    with pytest.raises(ModelImportError, match="broken.mat could not be read as a MAT-file"):
        load_descriptor_system(path)


def test_missing_c_is_named_with_the_file(tmp_path):
    ref = _model(np.random.default_rng(2))
    path = tmp_path / "no_c.mat"
    sio.savemat(path, {"E": ref["E"], "A": ref["A"], "B": ref["B"]})
    with pytest.raises(ModelImportError, match=r"missing required matrix C") as err:
        load_descriptor_system(path)
    assert "no_c.mat" in str(err.value)


# ----------------------------------------------------------------------------- MatrixMarket


def _write_mtx(folder, names: dict, ref: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for key, fname in names.items():
        if key in ref:
            sio.mmwrite(folder / fname, ref[key])


def test_mtx_directory_round_trip(tmp_path):
    ref = _model(np.random.default_rng(3))
    _write_mtx(tmp_path / "m", {k: f"{k}.mtx" for k in ref}, ref)
    _assert_same(load_descriptor_system(tmp_path / "m"), ref)


def test_mtx_prefix_file_round_trip_and_identity_e(tmp_path):
    ref = _model(np.random.default_rng(4))
    _write_mtx(tmp_path, {k: f"wing_{k}.mtx" for k in ref}, ref)
    _assert_same(load_descriptor_system(tmp_path / "wing_A.mtx"), ref)
    # a second model in the same folder without an E file: E = I
    no_e = {k: v for k, v in ref.items() if k != "E"}
    _write_mtx(tmp_path, {k: f"tail{k}.mtx" for k in no_e}, no_e)
    sys = load_descriptor_system(tmp_path / "tailA.mtx")
    _assert_same(sys, no_e | {"E": np.eye(9)})


def test_mtx_suitesparse_layout(tmp_path):
    ref = _model(np.random.default_rng(5))
    del ref["Bw"]
    names = {k: f"rail_9_{k}.mtx" for k in ref} | {"A": "rail_9.mtx"}
    _write_mtx(tmp_path / "rail_9", names, ref)
    _assert_same(load_descriptor_system(tmp_path / "rail_9"), ref)
    _assert_same(load_descriptor_system(tmp_path / "rail_9" / "rail_9.mtx", sign="+"), ref)


# ----------------------------------------------------------------------------- .npz


def test_npz_dense_round_trip(tmp_path):
    ref = _model(np.random.default_rng(6))
    path = tmp_path / "dense.npz"
    np.savez(path, **{k: _dense(v) for k, v in ref.items()})
    _assert_same(load_descriptor_system(path), ref)


def test_save_descriptor_npz_round_trip(tmp_path):
    ref = _model(np.random.default_rng(7))
    sys = DescriptorSystem(**ref, input_names=["T", "M"], output_names=["a", "b", "c"],
                           disturbance_names=["gust"])  # fmt: skip
    path = tmp_path / "sub" / "model.npz"
    save_descriptor_npz(sys, path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["model.npz"]  # no temp left
    with np.load(path) as data:
        assert {"E_data", "E_indices", "E_indptr", "E_shape", "A_data"} <= set(data.files)
    back = load_descriptor_system(path)
    _assert_same(back, ref)
    assert back.input_names == ["T", "M"] and back.disturbance_names == ["gust"]
    with pytest.raises(ValueError, match=r"\.npz"):
        save_descriptor_npz(sys, tmp_path / "model.bin")


def test_npz_incomplete_sparse_parts_are_named(tmp_path):
    path = tmp_path / "bad.npz"
    A = sp.csr_matrix(np.eye(3))
    np.savez(path, E=np.eye(3), A_data=A.data, A_indptr=A.indptr, A_shape=A.shape,
             B=np.ones(3), C=np.ones(3))  # fmt: skip
    with pytest.raises(ModelImportError, match="A_indices"):
        load_descriptor_system(path)


# ----------------------------------------------------------------------------- validation


def test_shape_mismatch_names_matrix_and_expected_shape(tmp_path):
    ref = _model(np.random.default_rng(8))
    path = tmp_path / "bad.npz"
    np.savez(path, E=_dense(ref["E"]), A=_dense(ref["A"]), B=ref["B"][:5], C=ref["C"])
    with pytest.raises(ModelImportError, match=r"B has shape 5 x 2, expected 9 x any"):
        load_descriptor_system(path)
    np.savez(path, E=_dense(ref["E"]), A=_dense(ref["A"]), B=ref["B"], C=ref["C"], D=np.ones(4))
    with pytest.raises(ModelImportError, match=r"D has shape .*expected 3 x 2"):
        load_descriptor_system(path)


def test_non_finite_entries_are_named(tmp_path):
    ref = _model(np.random.default_rng(9))
    A = _dense(ref["A"])
    A[2, 3] = np.nan
    path = tmp_path / "nan.npz"
    np.savez(path, E=_dense(ref["E"]), A=A, B=ref["B"], C=ref["C"])
    with pytest.raises(ModelImportError, match=r"A has 1 non-finite") as err:
        load_descriptor_system(path)
    assert "nan.npz" in str(err.value)


def test_one_dimensional_b_c_and_scalar_d(tmp_path):
    path = tmp_path / "siso.npz"
    np.savez(path, E=np.eye(3), A=-np.eye(3), B=np.ones(3), C=np.arange(3.0), D=np.array(0.5))
    sys = load_descriptor_system(path)
    assert sys.B.shape == (3, 1) and sys.C.shape == (1, 3) and sys.D.shape == (1, 1)


def test_input_and_disturbance_columns(tmp_path):
    rng = np.random.default_rng(10)
    ref = _model(rng, m=3)
    D = ref["D"].copy()
    D[:, 1] = 0.0
    path = tmp_path / "cols.npz"
    np.savez(path, E=_dense(ref["E"]), A=_dense(ref["A"]), B=ref["B"], C=ref["C"], D=D)
    sys = load_descriptor_system(path, disturbance_cols=[1])
    np.testing.assert_array_equal(sys.B, ref["B"][:, [0, 2]])
    np.testing.assert_array_equal(sys.Bw, ref["B"][:, [1]])
    np.testing.assert_array_equal(sys.D, D[:, [0, 2]])
    np.testing.assert_array_equal(sys.Dw, D[:, [1]])  # zero here
    sys = load_descriptor_system(path, input_cols=[2])
    assert sys.m == 1 and sys.Bw is None and sys.Dw is None
    # a disturbance column with a nonzero D keeps it as the disturbance's own Dw
    sys = load_descriptor_system(path, disturbance_cols=[0])
    np.testing.assert_array_equal(sys.Dw, D[:, [0]])
    np.testing.assert_array_equal(sys.D, D[:, [1, 2]])
    with pytest.raises(ModelImportError, match="out of range"):
        load_descriptor_system(path, input_cols=[3])
    with pytest.raises(ModelImportError, match="sign"):
        load_descriptor_system(path, sign="minus")


# ----------------------------------------------------------------------------- singular E


def _index_one(rng: np.random.Generator, same_perm: bool, n1: int = 10, k: int = 4) -> dict:
    """Index-1 system E = P_r [[E11, 0], [0, 0]] P_c with a non-diagonal E11."""
    n, m, p = n1 + k, 2, 3
    E11 = sp.random(n1, n1, density=0.3, random_state=rng) + 3.0 * sp.identity(n1)
    E = sp.block_diag([E11, sp.csr_matrix((k, k))]).toarray()
    A = rng.standard_normal((n, n)) * (rng.random((n, n)) < 0.4)
    A[:n1, :n1] -= 4.0 * np.eye(n1)
    A[n1:, n1:] += 5.0 * np.eye(k)  # A22 nonsingular: index 1
    B, C, D = rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m))
    Bw = rng.standard_normal((n, 1))
    v = np.linalg.solve(A[n1:, n1:], Bw[n1:])  # make C2 A22^-1 Bw2 = 0 (no w feed-through)
    C[:, n1:] -= (C[:, n1:] @ v) @ v.T / float(np.sum(v * v))
    pr = rng.permutation(n)
    pc = pr if same_perm else rng.permutation(n)
    ir, ic = np.argsort(pr), np.argsort(pc)
    return {
        "E": sp.csr_matrix(E[ir][:, ic]),
        "A": sp.csr_matrix(A[ir][:, ic]),
        "B": B[ir],
        "C": C[:, ic],
        "D": D,
        "Bw": Bw[ir],
    }


@pytest.mark.parametrize("same_perm", [True, False], ids=["rows=cols", "generic-pairing"])
def test_index_one_elimination_keeps_transfer_function(same_perm):
    full = DescriptorSystem(**_index_one(np.random.default_rng(11), same_perm))
    st = algebraic_structure(full)
    assert st.rows.size == st.cols.size == 4
    assert (st.rows.tolist() == st.cols.tolist()) == same_perm
    assert is_index_one(full)
    red = split_algebraic(full)
    assert red.n == 10 and red.m == 2 and red.p == 3 and red.n_disturbances == 1
    assert np.abs(red.D - full.D).max() > 1e-3  # the algebraic part adds feed-through
    w_only = DescriptorSystem(E=full.E, A=full.A, B=full.Bw, C=full.C)
    w_red = DescriptorSystem(E=red.E, A=red.A, B=red.Bw, C=red.C)
    for s in S_POINTS:
        assert _rel(transfer_function(red, [s])[0], transfer_function(full, [s])[0]) < 1e-10
        assert _rel(transfer_function(w_red, [s])[0], transfer_function(w_only, [s])[0]) < 1e-10


def test_transfer_function_matches_dense_formula():
    full = DescriptorSystem(**_index_one(np.random.default_rng(12), same_perm=False))
    s = 0.7 + 1.3j
    dense = full.C @ np.linalg.solve(s * full.E.toarray() - full.A.toarray(), full.B) + full.D
    assert _rel(transfer_function(full, [s])[0], dense) < 1e-12


def test_loader_eliminates_only_when_asked(tmp_path, caplog):
    ref = _index_one(np.random.default_rng(13), same_perm=True)
    path = tmp_path / "dae.npz"
    save_descriptor_npz(DescriptorSystem(**ref), path)
    with caplog.at_level(logging.INFO, logger="offline.model_import"):
        red = load_descriptor_system(path)
    assert red.n == 10 and "eliminated 4 algebraic variables" in caplog.text
    raw = load_descriptor_system(path, eliminate_algebraic=False)
    assert raw.n == 14
    for s in S_POINTS:
        assert _rel(transfer_function(red, [s])[0], transfer_function(raw, [s])[0]) < 1e-10


def test_disturbance_feedthrough_through_the_algebraic_part_becomes_dw():
    ref = _index_one(np.random.default_rng(14), same_perm=True)
    ref["C"] = np.random.default_rng(15).standard_normal(ref["C"].shape)
    full = DescriptorSystem(**ref)
    red = split_algebraic(full)
    assert np.abs(red.Dw).max() > 1e-3  # C2 A22^-1 Bw2 != 0
    both, both_red = full.with_disturbances_as_inputs(), red.with_disturbances_as_inputs()
    for s in S_POINTS:
        assert _rel(transfer_function(both_red, [s])[0], transfer_function(both, [s])[0]) < 1e-10


def test_singular_e_without_zero_rows_is_refused(tmp_path):
    E = np.eye(4)
    E[2:, 2:] = 1.0  # rank-deficient block, no zero row or column
    sys = DescriptorSystem(E=E, A=-np.eye(4), B=np.ones((4, 1)), C=np.ones((1, 4)))
    assert not is_index_one(sys)
    with pytest.raises(ModelImportError, match="no entirely zero rows"):
        split_algebraic(sys)
    path = tmp_path / "sing.npz"
    save_descriptor_npz(sys, path)
    with pytest.raises(ModelImportError, match="cannot be identified structurally"):
        load_descriptor_system(path)


def test_zero_rows_without_zero_columns_are_eliminated_with_a_feed_through():
    """E's zero row has no zero column: the input reaches x_2 = u algebraically and the
    others through E[0, 2] x_2' = u' (removed by the state change); G(s) = 3/(s + 1),
    plus 1 for the output that reads x_2 itself."""
    E = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    C = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    sys = DescriptorSystem(E=E, A=-np.eye(3), B=np.ones((3, 1)), C=C)
    st = algebraic_structure(sys)
    assert st.rows.tolist() == [2] and st.cols.size == 0
    assert is_index_one(sys)
    red = split_algebraic(sys)
    assert red.n == 2
    np.testing.assert_allclose(red.D, [[0.0], [1.0]], atol=1e-15)
    for s in S_POINTS:
        want = np.array([[3.0 / (s + 1.0)], [1.0]])
        assert _rel(transfer_function(red, [s])[0], want) < 1e-13
        assert _rel(transfer_function(sys, [s])[0], want) < 1e-13


def test_index_two_is_refused():
    # x1' = -x1 + z + u, x2' = x1 - 2 x2, 0 = x1 - x2: z is fixed only through x1'
    E = np.diag([1.0, 1.0, 0.0])
    A = np.array([[-1.0, 0.0, 1.0], [1.0, -2.0, 0.0], [1.0, -1.0, 0.0]])
    sys = DescriptorSystem(E=E, A=A, B=np.array([[1.0], [0.0], [0.0]]), C=np.eye(3))
    assert not is_index_one(sys)
    with pytest.raises(ModelImportError, match=r"index > 1: .* the remaining E"):
        split_algebraic(sys)


def test_too_many_algebraic_rows_are_refused():
    full = DescriptorSystem(**_index_one(np.random.default_rng(16), same_perm=True))
    with pytest.raises(ModelImportError, match="max_algebraic"):
        split_algebraic(full, max_algebraic=3)


def test_nonsingular_e_is_returned_unchanged():
    sys = DescriptorSystem(**_model(np.random.default_rng(17)))
    assert is_index_one(sys) and split_algebraic(sys) is sys


# ----------------------------------------------------------------- test models (FEM)


@pytest.mark.parametrize(
    ("make", "n_alg"),
    [(lambda: tubular_reactor(400), 1), (lambda: heat_plate(40, 30), 31)],
    ids=["tubular-reactor", "heat-plate"],
)
def test_fem_models_with_dirichlet_rows_import_through_a_mat_file(tmp_path, make, n_alg):
    """Zero rows of E whose columns are not zero (consistent mass), inputs only in those
    rows: imported from a .mat as a user would write it, eliminated, same G(s) for u and w."""
    full = make()
    st = algebraic_structure(full)
    assert st.rows.size == n_alg and st.cols.size == 0
    path = tmp_path / "model.mat"
    sio.savemat(path, {"E": full.E, "A": full.A, "B": np.hstack([full.B, full.Bw]), "C": full.C})
    red = load_descriptor_system(path, disturbance_cols=list(range(1, 1 + full.n_disturbances)))
    assert red.n == full.n - n_alg and red.m == 1 and red.n_disturbances == full.n_disturbances
    both, both_red = full.with_disturbances_as_inputs(), red.with_disturbances_as_inputs()
    for s in S_POINTS:
        assert _rel(transfer_function(both_red, [s])[0], transfer_function(both, [s])[0]) < 1e-10


def test_reactor_inlet_output_gets_its_feed_throughs():
    red = split_algebraic(tubular_reactor(200))
    # y_3 = c(0) = u + w_1 exactly
    np.testing.assert_allclose(red.D[2], [1.0], atol=1e-14)
    np.testing.assert_allclose(red.Dw[2], [1.0, 0.0], atol=1e-14)
    assert np.abs(red.C[2]).max() < 1e-14
