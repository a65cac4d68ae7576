"""Balanced truncation with the unstable part kept exactly (offline.reduction.unstable_part)
on the test models of offline.model_import.examples."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from offline.model_import import split_algebraic
from offline.model_import.examples import heat_plate, tubular_reactor
from offline.reduction import (
    UnstableSystemError,
    balanced_truncation,
    balanced_truncation_keeping_unstable,
    hinf_error_on_grid,
)
from rompc_core.systems import DescriptorSystem

OMEGAS = np.logspace(-2, 3, 60)


def _unstable_eigenvalues(sys: DescriptorSystem) -> np.ndarray:
    lam = sla.eigvals(sys.A.toarray(), sys.E.toarray())
    return np.sort_complex(lam[np.isfinite(lam) & (lam.real >= 0)])


def test_an_autocatalytic_reactor_keeps_its_unstable_modes_exactly():
    full = split_algebraic(tubular_reactor(300, damkohler=-8.0))
    want = _unstable_eigenvalues(full)
    assert want.size == 2  # two growing modes (dense check on n = 300)
    with pytest.raises(UnstableSystemError) as plain:
        balanced_truncation(full, tail_tol=1e-6)
    assert plain.value.eigenvalue is not None and plain.value.eigenvalue.real > 0
    bt, part = balanced_truncation_keeping_unstable(full, tail_tol=1e-6)
    np.testing.assert_allclose(np.sort_complex(part.eigenvalues), want, rtol=1e-9)
    lam_r = np.linalg.eigvals(bt.reduced.A.toarray())
    for lam in want:  # the reduced model has them too, to round-off
        assert np.min(np.abs(lam_r - lam)) < 1e-9 * abs(lam)
    assert np.sum(lam_r.real >= 0) == want.size
    # the error is the stable part's: below its balanced-truncation bound
    err = hinf_error_on_grid(full, bt.reduced, OMEGAS)
    assert err <= bt.error_bound, (err, bt.error_bound)
    assert bt.error_bound < 1e-4


def test_a_spurious_high_frequency_mode_outside_the_searched_disk_is_found_by_the_adi():
    """A barely unstable pair at 0.02 +- 400i, far from the shift 0.5 whose disk holds the
    plate's slow modes: the stable part's ADI diverges along it, it is added and kept."""
    plate = split_algebraic(heat_plate(30, 30))
    pair = sp.csr_matrix(np.array([[0.02, 400.0], [-400.0, 0.02]]))
    full = DescriptorSystem(
        E=sp.block_diag([plate.E, sp.identity(2)]),
        A=sp.block_diag([plate.A, pair]),
        B=np.vstack([plate.B, [[1.0], [0.5]]]),
        C=np.hstack([plate.C, np.full((plate.p, 2), 0.3)]),
        D=plate.D,
    )
    bt, part = balanced_truncation_keeping_unstable(full, tail_tol=1e-6)
    np.testing.assert_allclose(
        np.sort_complex(part.eigenvalues), [0.02 - 400j, 0.02 + 400j], rtol=1e-10
    )
    assert 0.5 + 0j not in part.search_radius or part.search_radius[0.5 + 0j] < 400.0
    assert hinf_error_on_grid(full, bt.reduced, OMEGAS) <= bt.error_bound


def test_a_stable_model_is_reduced_as_plain_balanced_truncation_does():
    full = split_algebraic(heat_plate(20, 20))
    bt, part = balanced_truncation_keeping_unstable(full, order=8)
    plain = balanced_truncation(full, order=8)
    assert part.n == 0 and part.search_radius[0.5 + 0j] > 0.0
    np.testing.assert_allclose(bt.hsv, plain.hsv, rtol=1e-10)
    assert bt.error_bound == pytest.approx(plain.error_bound, rel=1e-10)
