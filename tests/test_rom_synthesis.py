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


def test_rom_gust_input_gives_the_fom_s_quasi_steady_gust_load(setup):
    """``rom_gust_input``: a constant gust with the body held, once the fluid has settled,
    pushes the ROM's rigid body as it pushes the FOM's (the basis matches the fluid's
    zero-frequency moments, and the gust enters as the air-relative velocity)."""
    from offline.synthesis.gains import rom_gust_input
    from rompc_core.gust import gust_input

    fom, a, _, _, rom, mesh = setup
    e = sp.csr_matrix(fom.E)
    assert sp.triu(e, 1).nnz == 0 and sp.tril(e, -1).nnz == 0  # E = diag(I, M, A0)
    bg_std = gust_input(fom) / e.diagonal()[:, None]  # standard form: E^-1 Bg
    lu = OrderedLU(a[N_RIGID:, N_RIGID:], grid_permutation(mesh.ni, mesh.nj))
    bg_rom = rom_gust_input(rom)
    assert not np.any(bg_rom[:3])
    for g in (np.array([1.0, 0.0]), np.array([0.0, 1.0])):
        w = -lu.solve(bg_std[N_RIGID:] @ g)
        acc_full = (a[:N_RIGID, N_RIGID:] @ w + bg_std[:N_RIGID] @ g)[3:6]
        xf = -np.linalg.solve(rom.Ar[N_RIGID:, N_RIGID:], bg_rom[N_RIGID:] @ g)
        acc_rom = (rom.Ar[:N_RIGID, N_RIGID:] @ xf + bg_rom[:N_RIGID] @ g)[3:6]
        np.testing.assert_allclose(acc_rom, acc_full, rtol=1e-6, atol=1e-9 * np.abs(acc_full).max())
        assert np.abs(acc_full).max() > 0.1  # a 1 m/s gust moves this 40 kg aircraft


def test_a_gust_aware_estimator_estimates_a_gusty_flight_better(setup):
    """``estimator_gain(gust_noise=)``: L stays stabilising, and in a flight whose process
    noise is the Dryden gust's (white at its intensity) plus the paper's disturbance,
    its steady estimation error covariance is below the paper's L's (Kalman optimality:
    trace and every rigid-body variance)."""
    import scipy.linalg as sla

    from offline.synthesis.gains import estimator_gain, gust_process_noise

    *_, rom, _ = setup
    gust = gust_process_noise(rom, 15.0, 30.0, 30.48, np.radians(-1.3))
    assert np.all(np.linalg.eigvalsh(0.5 * (gust + gust.T)) > -1e-9 * np.abs(gust).max())
    l_paper = estimator_gain(rom.Ar, rom.Cr, rom.Bdr, D_MAX, V_MAX)
    l_gust = estimator_gain(rom.Ar, rom.Cr, rom.Bdr, D_MAX, V_MAX, gust_noise=gust)
    assert not np.allclose(l_gust, l_paper)
    qe = rom.Bdr @ np.diag(D_MAX**2) @ rom.Bdr.T + 1e-6 * np.eye(rom.n) + gust
    re = np.diag(V_MAX**2)
    cov = {}
    for name, lg in (("paper", l_paper), ("gust", l_gust)):
        acl = rom.Ar - lg @ rom.Cr
        assert np.max(np.linalg.eigvals(acl).real) < 0.0
        cov[name] = sla.solve_continuous_lyapunov(acl, -(qe + lg @ re @ lg.T))
    assert np.trace(cov["gust"]) < np.trace(cov["paper"])
    assert np.all(np.diag(cov["gust"])[:N_RIGID] <= np.diag(cov["paper"])[:N_RIGID] * (1 + 1e-9))


def test_dryden_white_noise_intensity_is_the_integral_of_the_autocovariance():
    """``white_noise_intensity``: pi times the one-sided Dryden PSD at zero frequency, and
    the numerical integral of each component's autocovariance."""
    from rompc_core.turbulence import DrydenParameters, dryden_psd, white_noise_intensity

    p = DrydenParameters.low_altitude(30.0, 7.7)
    v = 30.48
    w = white_noise_intensity(p, v)
    assert w[0] == pytest.approx(np.pi * dryden_psd("u", np.zeros(1), p.sigma_u, p.length_u, v)[0])
    assert w[1] == pytest.approx(np.pi * dryden_psd("w", np.zeros(1), p.sigma_w, p.length_w, v)[0])
    tau = np.linspace(0.0, 400.0, 400_001)
    r_u = p.sigma_u**2 * np.exp(-v * tau / p.length_u)
    r_w = p.sigma_w**2 * (1 - v * tau / (2 * p.length_w)) * np.exp(-v * tau / p.length_w)
    assert w[0] == pytest.approx(2 * np.trapezoid(r_u, tau), rel=1e-6)
    assert w[1] == pytest.approx(2 * np.trapezoid(r_w, tau), rel=1e-6)
    with pytest.raises(ValueError, match="airspeed must be positive"):
        white_noise_intensity(p, 0.0)
