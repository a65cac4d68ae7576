"""The FOM of eqs. (5)-(6): block structure, standard form, bordered solves, spectrum."""

import numpy as np
import pytest
import scipy.sparse as sp

from offline.fom import assemble_fom, fluid_subsystem, rightmost_eigenvalues, standard_form
from rompc_core.sparse_lu import BorderedLU, grid_permutation
from rompc_core.vehicle import N_RIGID


def test_standard_form_has_the_blocks_of_eq5(cfd_level1):
    m = cfd_level1.model
    fom = assemble_fom(m)
    a, b, bw = standard_form(fom)
    n = m.n_cfd
    assert a.shape == (N_RIGID + n, N_RIGID + n) and fom.C.shape == (6, N_RIGID + n)
    minv = np.linalg.inv(m.M)
    dense_rb = a[:6, :6].toarray()
    np.testing.assert_allclose(dense_rb[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]))
    np.testing.assert_allclose(dense_rb[3:, :3], minv @ m.E0, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(dense_rb[3:, 3:], minv @ m.E1, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(a[3:6, 6:].toarray(), minv @ m.P0, rtol=1e-13, atol=1e-12)
    fluid = a[6:, 6:] + sp.diags(1.0 / m.A0) @ m.H0
    assert abs(fluid).max() <= 1e-9 * abs(a[6:, 6:]).max()
    np.testing.assert_allclose(a[6:, :3].toarray(), -m.G0 / m.A0[:, None], rtol=1e-13)
    np.testing.assert_allclose(b[3:6], minv @ m.B0)
    np.testing.assert_allclose(bw[3:6], minv)
    assert not np.any(b[6:]) and not np.any(b[:3])
    np.testing.assert_array_equal(fom.C[:, :6], np.eye(6))


def test_fluid_subsystem_feeds_the_rigid_body_through_p0(cfd_level1):
    m = cfd_level1.model
    fluid = fluid_subsystem(m)
    assert (fluid.m, fluid.p, fluid.n) == (6, 3, m.n_cfd)
    np.testing.assert_array_equal(fluid.C, m.P0)


def test_bordered_lu_solves_fom_shaped_systems_exactly(cfd_level1):
    mesh = cfd_level1.mesh
    a, _, _ = standard_form(assemble_fom(cfd_level1.model))
    matrix = (sp.eye(a.shape[0]) - 0.01 * a).tocsr()  # one backward-Euler step
    lu = BorderedLU(matrix, grid_permutation(mesh.ni, mesh.nj))
    rhs = np.random.default_rng(3).standard_normal(a.shape[0])
    for trans, mat in (("N", matrix), ("T", matrix.T)):
        x = lu.solve(rhs, trans=trans)
        assert np.linalg.norm(mat @ x - rhs) <= 1e-10 * np.linalg.norm(rhs), trans


def test_positions_are_integrators_and_the_rest_is_reported(cfd_level1):
    mesh = cfd_level1.mesh
    a, _, _ = standard_form(assemble_fom(cfd_level1.model))
    order = grid_permutation(mesh.ni, mesh.nj)
    lam = rightmost_eigenvalues(a, order)
    # the loads do not depend on where the wing is: p_x and p_z are pure integrators
    assert np.sum(np.abs(lam) < 1e-8) >= 1
    assert lam[0].real >= -1e-8
    # the shifts in threads (the default) give what one after the other gives, bit for
    # bit: each shift's ARPACK start vector is seeded
    np.testing.assert_array_equal(rightmost_eigenvalues(a, order, workers=1), lam)
    with pytest.raises(ValueError, match="workers"):
        rightmost_eigenvalues(a, order, workers=0)
