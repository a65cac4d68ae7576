"""Coupled ROM (eqs. 7-8), gains (paper V.B) and the error system (eq. 17).

The fluid basis here is a small rational Krylov basis, so that these checks do not
depend on balanced truncation (tested on its own)."""

import numpy as np
import pytest
import scipy.sparse as sp

from offline.fom import assemble_fom, standard_form
from offline.rom import couple_rom
from offline.synthesis.error_system import assemble_error_system, error_system_eigenvalues
from offline.synthesis.gains import design_gains
from rompc_core.sparse_lu import OrderedLU, grid_permutation
from rompc_core.systems import zoh
from rompc_core.vehicle import N_RIGID

D_MAX = np.array([1.0, 10.0, 0.1])
V_MAX = np.array([0.1, 0.1, np.radians(0.5), 0.1, 0.1, np.radians(1.0)])


@pytest.fixture(scope="module")
def setup(cfd_level1):
    m, mesh = cfd_level1.model, cfd_level1.mesh
    fom = assemble_fom(m)
    a, b, bw = standard_form(fom)
    inputs = -np.hstack([m.G0, m.C0])
    cols = [
        OrderedLU(m.H0 + s * sp.diags(m.A0), grid_permutation(mesh.ni, mesh.nj)).solve(inputs)
        for s in (0.0, 5.0, 30.0)
    ]
    v = np.linalg.qr(np.hstack(cols))[0]
    w = v @ np.linalg.inv(v.T @ (m.A0[:, None] * v)).T  # W^T A0 V = I
    rom = couple_rom(a, b, bw, fom.C, v, w, m.A0)
    return fom, a, b, bw, rom, mesh


def test_rom_is_biorthogonal_and_keeps_the_rigid_body_states(setup):
    _, _, b, _, rom, _ = setup
    assert rom.biorthogonality_error < 1e-10
    np.testing.assert_array_equal(rom.Cr[:, :N_RIGID], np.eye(6))
    assert not np.any(rom.Cr[:, N_RIGID:])
    # the kinematic rows are exact: d/dt position = velocity
    np.testing.assert_allclose(rom.Ar[:3, 3:6], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rom.Br[3:6], b[3:6], rtol=1e-12)
    x = np.random.default_rng(0).standard_normal(rom.n)
    np.testing.assert_allclose(rom.restrict(rom.lift(x)), x, atol=1e-10)


def test_rom_matches_the_fom_steady_gain(setup):
    # Krylov basis at s = 0 matches the moments at zero frequency: the static
    # response of pitch acceleration to pitch angle (the aerodynamic stiffness).
    _, a, _, _, rom, mesh = setup
    xf = np.zeros(a.shape[0])
    xf[2] = 1e-3
    # quasi-static fluid response: A_ff w = -A_f,rb xi
    lu = OrderedLU(a[N_RIGID:, N_RIGID:], grid_permutation(mesh.ni, mesh.nj))
    xf[N_RIGID:] = -lu.solve(a[N_RIGID:, :N_RIGID] @ xf[:N_RIGID])
    acc_full = (a @ xf)[5]
    xr = np.zeros(rom.n)
    xr[2] = 1e-3
    xr[N_RIGID:] = -np.linalg.solve(
        rom.Ar[N_RIGID:, N_RIGID:], rom.Ar[N_RIGID:, :N_RIGID] @ xr[:N_RIGID]
    )
    acc_rom = (rom.Ar @ xr)[5]
    assert acc_rom == pytest.approx(acc_full, rel=1e-6)


def test_gains_stabilise_the_rom_and_zoh_is_exact(setup):
    *_, rom, _ = setup
    g = design_gains(rom, D_MAX, V_MAX)
    assert np.max(np.linalg.eigvals(rom.Ar + rom.Br @ g.K).real) < 0
    assert np.max(np.linalg.eigvals(rom.Ar - g.L @ rom.Cr).real) < 0
    _, bd = zoh(rom.Ar, rom.Br, 0.05)
    # ZOH of a constant input: integrate x' = A x + B u with many RK4 substeps
    x, u = np.zeros(rom.n), np.array([1.0, 0.5])
    h = 0.05 / 400
    for _ in range(400):
        k1 = rom.Ar @ x + rom.Br @ u
        k2 = rom.Ar @ (x + h / 2 * k1) + rom.Br @ u
        k3 = rom.Ar @ (x + h / 2 * k2) + rom.Br @ u
        k4 = rom.Ar @ (x + h * k3) + rom.Br @ u
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(bd @ u, x, rtol=1e-8, atol=1e-12)


def test_error_system_is_stable_on_the_full_size_model(setup):
    fom, a, b, bw, rom, mesh = setup
    g = design_gains(rom, D_MAX, V_MAX)
    err = assemble_error_system(a, b, bw, fom.C, rom, g.K, g.L)
    assert err.A.shape == (a.shape[0] + rom.n,) * 2
    lam = error_system_eigenvalues(err, grid_permutation(mesh.ni, mesh.nj))
    assert lam[0].real < 0.0, lam[:4]


def test_error_system_reproduces_the_closed_loop_equations(setup):
    # eps' computed from A_eps, B_eps, G_eps equals e', delta' from the four
    # component equations (FOM, nominal ROM, estimator, control law)
    fom, a, b, bw, rom, _ = setup
    g = design_gains(rom, D_MAX, V_MAX)
    err = assemble_error_system(a, b, bw, fom.C, rom, g.K, g.L)
    rng = np.random.default_rng(5)
    xf = rng.standard_normal(a.shape[0]) * 1e-3
    xbar, xhat = rng.standard_normal(rom.n), rng.standard_normal(rom.n)
    ubar, d, v = rng.standard_normal(2), rng.standard_normal(3), rng.standard_normal(6)
    u = ubar + g.K @ (xhat - xbar)
    xf_dot = a @ xf + b @ u + bw @ d
    xbar_dot = rom.Ar @ xbar + rom.Br @ ubar
    y = fom.C @ xf + v
    xhat_dot = rom.Ar @ xhat + rom.Br @ u + g.L @ (y - rom.Cr @ xhat)
    e_dot = xf_dot - rom.lift(xbar_dot)
    delta_dot = xhat_dot - xbar_dot
    eps = np.concatenate([xf - rom.lift(xbar), xhat - xbar])
    eps_dot = err.A @ eps + err.B @ np.concatenate([xbar, ubar]) + err.G @ np.concatenate([d, v])
    np.testing.assert_allclose(
        eps_dot, np.concatenate([e_dot, delta_dot]), rtol=1e-9, atol=1e-9 * np.abs(eps_dot).max()
    )
