"""Nested-dissection ordering: a true permutation, less fill than COLAMD, exact solves."""

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.cfd.mesh import MeshSpec, build_mesh
from rompc_core.euler.residual import EulerResidual, FlowCondition
from rompc_core.sparse_lu import OrderedLU, grid_permutation, nested_dissection_cells


def test_nested_dissection_is_a_permutation_of_the_cells():
    for ni, nj in ((32, 20), (64, 40), (50, 13)):
        cells = nested_dissection_cells(ni, nj)
        assert np.array_equal(np.sort(cells), np.arange(ni * nj))
    perm = grid_permutation(8, 5, n_extra=6, extra_first=True)
    assert np.array_equal(np.sort(perm), np.arange(8 * 5 * 4 + 6))
    assert np.array_equal(perm[-6:], np.arange(6))


def test_ordered_lu_solves_the_implicit_euler_matrix_with_less_fill():
    mesh = build_mesh(MeshSpec(level=2))
    problem = EulerResidual(mesh, FlowCondition(0.09, 0.03), np.array([0.22, 0.0]))
    w = problem.freestream_state()
    jac = problem.state_jacobian(w)
    matrix = (sp.diags(problem.cell_areas_vector()) + 10.0 * jac).tocsc()
    lu = OrderedLU(matrix, grid_permutation(mesh.ni, mesh.nj))
    assert not lu.fallback
    rhs = np.random.default_rng(0).standard_normal(matrix.shape[0])
    for trans, mat in (("N", matrix), ("T", matrix.T)):
        x = lu.solve(rhs, trans=trans)
        assert np.linalg.norm(mat @ x - rhs) <= 1e-10 * np.linalg.norm(rhs)
    default = spla.splu(matrix)
    assert lu.fill < 0.8 * (default.L.nnz + default.U.nnz), (lu.fill, default.L.nnz)
