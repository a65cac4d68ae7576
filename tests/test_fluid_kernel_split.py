"""The two-chain split of the fluid kernel (rompc_core.fluid_kernel, workers=2) against the
single chain of transposed solves (workers=1), on the level-1 FOM."""

import numpy as np
import pytest

from offline.fom import assemble_fom
from rompc_core.fluid_kernel import fluid_kernel
from rompc_core.sparse_lu import OrderedLU, grid_permutation
from rompc_core.vehicle import N_RIGID

H = 0.01


@pytest.fixture(scope="module")
def fom_order(cfd_level1):
    mesh = cfd_level1.mesh
    return assemble_fom(cfd_level1.model), grid_permutation(mesh.ni, mesh.nj)


@pytest.fixture(scope="module")
def kernels(fom_order):
    """Serial and split kernels at the production tolerance (1e-14), run to the decay."""
    fom, order = fom_order
    return (
        fluid_kernel(fom, H, order, max_lags=5000, workers=1),
        fluid_kernel(fom, H, order, max_lags=5000, workers=2),
    )


def _assert_same_kernel(serial, split, rel=1e-10):
    assert split.lags == serial.lags
    peak = float(np.max(np.abs(serial.f)))
    worst = float(np.max(np.abs(split.f - serial.f))) / peak
    assert worst <= rel, f"split kernel differs by {worst:.2e} of the peak"
    assert abs(split.truncation - serial.truncation) <= rel


def _original_chain(fom, h, order, max_lags, rel_tol):
    """The kernel loop as it was before the split (the reference for workers=1)."""
    s = (fom.E - h * fom.A).tocsr()
    e22 = fom.E.tocsr()[N_RIGID:, N_RIGID:].tocsr()
    s12 = s[:N_RIGID, N_RIGID:].tocsr()
    rows = np.flatnonzero(np.abs(s12).sum(axis=1).A1 > 0.0)
    lu = OrderedLU(s[N_RIGID:, N_RIGID:], order)
    y = lu.solve(s[N_RIGID:, :N_RIGID].toarray())
    psi_t = e22.T @ lu.solve(s12[rows].toarray().T, trans="T")
    kernels, peak = [], 0.0
    for _ in range(max_lags):
        f_l = psi_t.T @ y
        size = float(np.max(np.abs(f_l)))
        peak = max(peak, size)
        kernels.append(f_l)
        if peak > 0.0 and size <= rel_tol * peak and len(kernels) > 10:
            return np.asarray(kernels), size / peak
        psi_t = e22.T @ lu.solve(psi_t, trans="T")
    return np.asarray(kernels), float(np.max(np.abs(kernels[-1]))) / peak


def test_split_kernel_equals_the_serial_chain(kernels):
    """Same lags (in order), same truncation lag, same numbers to 1e-10 of the peak; the
    other fields and the free response of a fluid state are those of the serial kernel."""
    serial, split = kernels
    _assert_same_kernel(serial, split)
    assert 50 < serial.lags < 5000 and serial.truncation <= 1e-14  # stopped by the decay
    for name in ("sigma", "e11", "hb1", "hbw1", "load_rows", "y", "s12_rows"):
        np.testing.assert_array_equal(getattr(split, name), getattr(serial, name), err_msg=name)
    assert (split.e22 != serial.e22).nnz == 0
    w0 = 1e-3 * np.random.default_rng(5).standard_normal(serial.y.shape[0])
    a, b = serial.free_response(w0, 60), split.free_response(w0, 60)
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14 * np.max(np.abs(a)))


def test_split_stops_at_the_same_lag_as_the_serial_chain(fom_order):
    """Tolerances whose first decayed lag is odd (F_{2a-1} = psi_a chi_{a-1}, the first
    product of a lockstep step) and even (F_{2a} = psi_a chi_a, the second); 0.5 is
    passed at lag 1 but the rule keeps lags 0..10 whatever their size."""
    fom, order = fom_order
    last = set()
    for rel_tol in (0.5, 1e-3, 1e-4, 1e-6):
        serial = fluid_kernel(fom, H, order, max_lags=5000, rel_tol=rel_tol, workers=1)
        split = fluid_kernel(fom, H, order, max_lags=5000, rel_tol=rel_tol, workers=2)
        _assert_same_kernel(serial, split)
        assert serial.truncation <= rel_tol and serial.lags < 5000
        last.add((serial.lags - 1) % 2)
        if rel_tol == 0.5:
            assert serial.lags == 11
    assert last == {0, 1}


@pytest.mark.parametrize("max_lags", [1, 2, 3, 11, 12, 40, 41])
def test_split_keeps_the_max_lags_cap(fom_order, max_lags):
    """``max_lags`` below the decay: exactly that many lags, the truncation of the last."""
    fom, order = fom_order
    serial = fluid_kernel(fom, H, order, max_lags=max_lags, workers=1)
    split = fluid_kernel(fom, H, order, max_lags=max_lags, workers=2)
    assert serial.lags == max_lags
    _assert_same_kernel(serial, split)
    assert split.truncation > 1e-14


def test_one_worker_is_the_original_chain(fom_order, kernels):
    """workers=1 runs the original loop: the same numbers bit for bit."""
    fom, order = fom_order
    f, truncation = _original_chain(fom, H, order, 5000, 1e-14)
    serial = kernels[0]
    assert serial.truncation == truncation
    np.testing.assert_array_equal(serial.f[:, serial.load_rows, :], f)


def test_split_is_reproducible(fom_order, kernels):
    """The lockstep schedule does not depend on which thread finishes first: the split
    gives the same kernel bit for bit on every run (the graph tests compare exactly)."""
    fom, order = fom_order
    again = fluid_kernel(fom, H, order, max_lags=5000, workers=2)
    np.testing.assert_array_equal(again.f, kernels[1].f)
    assert again.truncation == kernels[1].truncation


@pytest.mark.parametrize("workers", [0, -1, 1.5, True])
def test_bad_workers_are_refused(fom_order, workers):
    fom, order = fom_order
    with pytest.raises(ValueError, match="workers"):
        fluid_kernel(fom, H, order, max_lags=20, workers=workers)
