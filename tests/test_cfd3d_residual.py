"""The 3-D ALE Euler residual on the O-H half-span mesh (issue 14): free-stream
preservation on the moving mesh, exact Jacobians, conservation across the slit, the
symmetry plane, and steady solutions."""

from __future__ import annotations

import numpy as np
import pytest

from offline.cfd.steady import SteadySolver
from offline.cfd3d.mesh import Mesh3DSpec, build_mesh3d
from rompc_core.euler.residual import FlowCondition
from rompc_core.euler.residual3d import EulerResidual3D

MACH = 30.48 / 340.29
CG = np.array([0.62, 0.0])  # m, on the root chord
XI = np.array([0.03, -0.02, np.radians(4.0)])
XI_DOT = np.array([0.01, -0.004, 0.02])


@pytest.fixture(scope="module")
def mesh1():
    return build_mesh3d(Mesh3DSpec(level=1))


@pytest.fixture(scope="module")
def mesh0():
    return build_mesh3d(Mesh3DSpec(level=0))


def _perturbed(problem: EulerResidual3D, seed: int = 0, size: float = 0.02) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return problem.freestream_state() * (1.0 + size * rng.standard_normal(problem.shape))


def test_uniform_flow_is_preserved_on_the_rigidly_moving_mesh(mesh1):
    problem = EulerResidual3D(mesh1, FlowCondition(MACH, np.radians(3.0)), CG, wall="farfield")
    w = problem.freestream_state()
    fi, fj, fk = problem.face_fluxes(w, XI, XI_DOT)
    scale = max(np.abs(f).max() for f in (fi, fj, fk))
    res = problem.residual(w, XI, XI_DOT)
    assert np.abs(res).max() <= 1e-12 * scale
    # and the motion is not trivial: the moving mesh's fluxes differ from the fixed one's
    fixed = problem.face_fluxes(w)[0]
    assert np.abs(fixed - fi).max() > 1e-3 * scale


def test_jacobian_is_exact_against_complex_step_and_finite_differences(mesh1):
    problem = EulerResidual3D(mesh1, FlowCondition(MACH, np.radians(2.0)), CG)
    w = _perturbed(problem)
    jac = problem.state_jacobian(w, XI, XI_DOT)
    x0 = problem.to_vector(w)

    def f(x):
        return problem.to_vector(problem.residual(problem.to_field(x), XI, XI_DOT))

    rng = np.random.default_rng(1)
    v = rng.standard_normal(x0.size)
    directional = np.imag(f(x0 + 1e-30j * v)) / 1e-30  # every column, any missed entry shows
    jv = jac @ v
    assert np.abs(jv - directional).max() <= 1e-12 * np.abs(directional).max()
    # worst 5x5 block against central differences, column by column of a few cells
    h = 1e-6
    worst = 0.0
    for cell in rng.integers(0, problem.n_state // 5, 6):
        for comp in range(5):
            e = np.zeros(x0.size)
            e[5 * cell + comp] = h * max(1.0, abs(x0[5 * cell + comp]))
            fd = (f(x0 + e) - f(x0 - e)) / (2.0 * e[5 * cell + comp])
            col = jac[:, 5 * cell + comp].toarray().ravel()
            worst = max(worst, np.abs(col - fd).max() / np.abs(col).max())
    assert worst <= 1e-6


def test_slit_fluxes_cancel_and_the_interior_telescopes(mesh1):
    """Summed over all cells the residual is the flux through the far field alone: the
    slit's faces, seen from both sides, cancel, the wall and the symmetry plane carry no
    mass."""
    problem = EulerResidual3D(mesh1, FlowCondition(MACH, np.radians(2.0)), CG)
    w = _perturbed(problem, seed=3)
    res = problem.residual(w, XI, XI_DOT)
    _, fj, fk = problem.face_fluxes(w, XI, XI_DOT)
    far = fj[:, :, -1].sum(axis=(1, 2)) + fk[..., -1].sum(axis=(1, 2))
    inner = fj[:, :, 0].sum(axis=(1, 2)) + fk[..., 0].sum(axis=(1, 2))
    total = res.sum(axis=(1, 2, 3))
    scale = np.abs(fj).max()
    np.testing.assert_allclose(total, far - inner, atol=1e-12 * scale * res[0].size)
    kt = problem.k_tip
    slit = fj[:, :, 0, kt:]
    mirror = slit[:, ::-1]  # face (ni - 1 - i) is face i seen from the other side
    assert np.abs(slit + mirror).max() <= 1e-13 * scale
    assert np.abs(fj[0, :, 0, :kt]).max() == 0.0  # no mass through the wall
    assert np.abs(fk[0, :, :, 0]).max() <= 1e-15 * scale  # nor through the symmetry plane


@pytest.fixture(scope="module")
def steady0(mesh0):
    out = {}
    for deg in (0.0, 2.0, -2.0):
        problem = EulerResidual3D(mesh0, FlowCondition(MACH, np.radians(deg)), CG)
        out[deg] = (problem, SteadySolver().solve(problem))
    return out


def test_steady_solve_converges_and_the_symmetric_wing_has_no_lift_at_zero_incidence(steady0):
    for problem, result in steady0.values():
        assert result.rel_residual <= 1e-11
        assert np.all(np.isfinite(result.w))
    problem, result = steady0[0.0]
    fx, fz, moment = problem.loads(result.w)
    lift_scale = abs(steady0[2.0][0].loads(steady0[2.0][1].w)[1])
    assert abs(fz) <= 1e-9 * lift_scale
    assert abs(moment) <= 1e-9 * lift_scale
    assert fx > 0.0  # numerical drag of the coarse inviscid mesh, aft


def test_loads_are_antisymmetric_in_incidence_and_lift_is_positive(steady0):
    (pp, rp), (pm, rm) = steady0[2.0], steady0[-2.0]
    lp, lm = pp.loads(rp.w), pm.loads(rm.w)
    assert lp[1] > 0.0
    np.testing.assert_allclose(lp[1], -lm[1], rtol=1e-8)
    np.testing.assert_allclose(lp[2], -lm[2], rtol=1e-8)
    np.testing.assert_allclose(lp[0], lm[0], rtol=1e-8)
    y, lift = pp.span_loading(rp.w)
    assert np.all(lift > 0.0) and np.all(np.diff(y) > 0.0)
    # the spanwise loading integrates to the lift of the half wing
    alpha = pp.flow.alpha
    half_lift = 0.5 * (lp[1] * np.cos(alpha) - lp[0] * np.sin(alpha))
    widths = np.diff(pp.mesh.y_stations / pp.length)[: pp.k_tip]
    np.testing.assert_allclose((lift * widths).sum(), half_lift, rtol=1e-12)
