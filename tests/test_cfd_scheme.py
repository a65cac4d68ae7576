"""The finite-volume scheme: consistency, invariances, free-stream preservation, low Mach."""

import numpy as np
import pytest

from offline.cfd.mesh import MeshSpec, build_mesh
from offline.cfd.steady import solve_steady
from offline.cfd.verify import freestream_residual
from rompc_core.euler.flux import FluxOptions, roe_flux
from rompc_core.euler.gas import GAMMA, conservative, primitive
from rompc_core.euler.jacobian import check_colouring, colour_cells
from rompc_core.euler.residual import EulerResidual, FlowCondition

MACH = 0.0896


def _physical_flux(q, n, vg):
    rho, u, v, p = q
    un = u * n[0] + v * n[1]
    ur = un - (vg[0] * n[0] + vg[1] * n[1])
    e = p / (GAMMA - 1) + 0.5 * rho * (u * u + v * v)
    return np.stack([rho * ur, rho * u * ur + p * n[0], rho * v * ur + p * n[1], e * ur + p * un])


def _random_states(rng, k=50):
    return np.stack(
        [
            1 + 0.1 * rng.standard_normal(k),
            MACH * rng.standard_normal(k),
            MACH * rng.standard_normal(k),
            1 / GAMMA + 0.01 * rng.standard_normal(k),
        ]
    )


def test_roe_flux_is_consistent_with_the_physical_ale_flux():
    rng = np.random.default_rng(1)
    q = _random_states(rng)
    ang = rng.uniform(0, 2 * np.pi, q.shape[1])
    n = np.stack([np.cos(ang), np.sin(ang)])
    vg = 0.01 * rng.standard_normal((2, q.shape[1]))
    for fix in (True, False):
        f = roe_flux(q, q, n, vg, MACH, FluxOptions(low_mach_fix=fix), GAMMA)
        np.testing.assert_allclose(f, _physical_flux(q, n, vg), rtol=0, atol=1e-14)


def test_roe_flux_is_rotation_invariant():
    rng = np.random.default_rng(2)
    ql, qr = _random_states(rng), _random_states(rng)
    n = np.array([[1.0], [0.0]]) * np.ones(ql.shape[1])
    zero = np.zeros_like(n)
    f = roe_flux(ql, qr, n, zero, MACH, FluxOptions(), GAMMA)
    phi = 0.7
    c, s = np.cos(phi), np.sin(phi)

    def rot(q):
        return np.stack([q[0], c * q[1] - s * q[2], s * q[1] + c * q[2], q[3]])

    fr = roe_flux(
        rot(ql), rot(qr), np.stack([c * n[0], s * n[0]]), zero, MACH, FluxOptions(), GAMMA
    )
    np.testing.assert_allclose(fr[[0, 3]], f[[0, 3]], atol=1e-14)
    np.testing.assert_allclose(fr[1], c * f[1] - s * f[2], atol=1e-14)


def test_conservative_primitive_round_trip():
    rng = np.random.default_rng(3)
    q = _random_states(rng)
    np.testing.assert_allclose(primitive(conservative(q)), q, rtol=1e-14)


@pytest.mark.parametrize("level", [1, 2])
def test_freestream_is_preserved_on_a_rigidly_moving_mesh(level):
    mesh = build_mesh(MeshSpec(level=level))
    problem = EulerResidual(
        mesh, FlowCondition(MACH, np.radians(2.0)), np.array([0.22, 0.0]), wall="farfield"
    )
    rng = np.random.default_rng(level)
    for _ in range(3):
        xi = rng.standard_normal(3) * np.array([0.5, 0.5, 0.1])
        xi_dot = rng.standard_normal(3) * 0.05
        rel = freestream_residual(problem, xi, xi_dot)
        assert rel <= 1e-12, f"free-stream residual {rel:.2e} on a moving mesh"


def test_colouring_separates_every_stencil():
    for ni, nj in ((32, 20), (64, 40), (48, 7)):
        colours = colour_cells(ni, nj)
        assert check_colouring(colours)
        assert colours.max() + 1 <= 20


def _spurious_drag(options: FluxOptions) -> float:
    mesh = build_mesh(MeshSpec(level=1))
    alpha = np.radians(2.0)
    problem = EulerResidual(
        mesh, FlowCondition(MACH, alpha), np.array([0.22, 0.0]), options=options
    )
    w = solve_steady(problem).w
    f = problem.loads(w)
    return (f[0] * np.cos(alpha) + f[1] * np.sin(alpha)) / (0.5 * MACH**2)


def test_low_mach_fix_removes_most_of_the_spurious_drag():
    # Inviscid subsonic flow has no drag (d'Alembert); what the scheme shows is its
    # numerical dissipation.  Plain Roe at M = 0.09 is over-dissipative by O(1/M).
    plain = _spurious_drag(FluxOptions(low_mach_fix=False))
    fixed = _spurious_drag(FluxOptions(low_mach_fix=True))
    assert 0 < fixed < plain / 4, (fixed, plain)
