"""The banded interior point of the error-bound LPs (paper IV.E): its bound is valid
for any iterate, tight at convergence, and agrees with HiGHS's simplex optimum."""

import numpy as np
import pytest

from offline.synthesis.banded_lp import BandedBoxLP
from offline.synthesis.tightening import RPartLP, r_part_lp


def _system(seed: int, n: int = 4, m: int = 2):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    ad = q @ np.diag(rng.uniform(0.5, 0.97, n)) @ q.T
    bd = rng.standard_normal((n, m))
    r_box = rng.uniform(0.5, 3.0, n + m)
    return ad, bd, r_box, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_banded_bound_equals_the_simplex_optimum(seed):
    ad, bd, r_box, rng = _system(seed)
    window = 40
    coeff = rng.standard_normal((window, r_box.size))
    exact, seq = r_part_lp(coeff, ad, bd, r_box, solver="simplex")
    # the simplex optimum is attained by a feasible trajectory: it is the true maximum
    np.testing.assert_allclose(seq[1:, :4], seq[:-1] @ np.hstack([ad, bd]).T, atol=1e-9)
    assert float(np.sum(coeff * seq)) == pytest.approx(exact, rel=1e-9)
    banded, _ = r_part_lp(coeff, ad, bd, r_box, solver="banded")
    assert exact * (1 - 1e-12) <= banded <= exact * (1 + 1e-8)


def test_an_unconverged_iterate_still_gives_a_valid_bound():
    """Rigour does not depend on convergence: after 3 iterations the bound is looser
    but still above the true maximum."""
    ad, bd, r_box, rng = _system(5)
    window = 30
    coeff = rng.standard_normal((window, r_box.size))
    exact, _ = r_part_lp(coeff, ad, bd, r_box, solver="simplex")
    lp = BandedBoxLP(ad, bd, r_box, window)
    early, _, y, info = lp.maximise(coeff, max_iter=3)
    assert info["iterations"] == 3 and info["gap"] > 1e-6
    assert early >= exact * (1 - 1e-12)
    # the returned multipliers, in the unscaled rows, give the same bound
    assert RPartLP(ad, bd, r_box, window, solver="ipm").dual_bound(coeff, y) == pytest.approx(
        early, rel=1e-10
    )


def test_bad_input_names_the_field():
    ad, bd, r_box, _ = _system(0)
    with pytest.raises(ValueError, match="r_box"):
        BandedBoxLP(ad, bd, -r_box, 10)
    with pytest.raises(ValueError, match="window"):
        BandedBoxLP(ad, bd, r_box, 1)
    with pytest.raises(ValueError, match="coeff must have shape"):
        BandedBoxLP(ad, bd, r_box, 10).maximise(np.zeros((9, r_box.size)))
    with pytest.raises(ValueError, match="solver"):
        RPartLP(ad, bd, r_box, 10, solver="cplex")
