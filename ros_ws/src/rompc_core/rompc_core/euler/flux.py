"""Upwind numerical flux: Roe's approximate Riemann solver in ALE form with a low-Mach fix.

For a face with unit normal ``n`` moving with velocity ``v_g`` the ALE flux is
``F(w).n - w (v_g.n)``; its Jacobian has the eigenvalues ``U - v_g.n`` and
``U - v_g.n +- c`` with the eigenvectors of the fixed-mesh flux (``U = u.n``).

Roe's dissipation is written in wave strengths (Blazek, *Computational Fluid
Dynamics*, sec. 4.3.3)::

    a_-  = |U_r - c| (dp - rho c z dU) / (2 c^2)
    a_0  = |U_r| (drho - dp / c^2),        a_s = |U_r| rho
    a_+  = |U_r + c| (dp + rho c z dU) / (2 c^2)

with Roe averages.  ``z = 1`` is Roe's scheme; the low-Mach fix of Rieper (J. Comput.
Phys. 230, 2011) scales the normal-velocity jump in the acoustic waves by the local
Mach number, ``z = min(1, sqrt(M_r^2 + (eps M_inf)^2))``, which removes the
O(1/M) over-dissipation of the pressure field that makes plain upwind schemes
wrong at M ~ 0.1.  ``|.|`` is the smooth ``sqrt(x^2 + (delta c)^2)`` so that the
scheme is differentiable everywhere (exact Jacobians).

Every operation is complex-analytic (no abs/max/min on complex numbers), so the
flux can be differentiated by the complex step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FluxOptions:
    """Switches of the numerical flux.

    ``low_mach_fix``: Rieper's fix on (default) or plain Roe.  ``mach_floor``: the
    fix's lower bound on ``z`` as a multiple of the free-stream Mach number.
    ``abs_smoothing``: ``delta`` of the smooth absolute value (fraction of ``c``).
    """

    low_mach_fix: bool = True
    mach_floor: float = 0.2
    abs_smoothing: float = 1e-3


def _smooth_abs(x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    return np.sqrt(x * x + delta * delta)


def roe_flux(
    ql: np.ndarray,
    qr: np.ndarray,
    normal: np.ndarray,
    grid_velocity: np.ndarray,
    mach_inf: float,
    options: FluxOptions,
    gamma: float,
) -> np.ndarray:
    """ALE Roe flux per unit face length from left to right primitive states.

    ``ql``, ``qr``: primitives ``[rho, u, v, p]`` (axis 0); ``normal``: unit normal
    (2, ...) from left to right; ``grid_velocity``: face velocity (2, ...).
    Returns ``F.n - w (v_g.n) - |A| dw / 2`` as a (4, ...) array.
    """
    nx, ny = normal
    gx, gy = grid_velocity
    vgn = gx * nx + gy * ny
    rl, ul, vl, pl = ql
    rr, ur, vr, pr = qr
    g1 = gamma - 1.0

    el = pl / g1 + 0.5 * rl * (ul * ul + vl * vl)
    er = pr / g1 + 0.5 * rr * (ur * ur + vr * vr)
    hl = (el + pl) / rl
    hr = (er + pr) / rr
    unl = ul * nx + vl * ny
    unr = ur * nx + vr * ny
    url = unl - vgn
    urr = unr - vgn

    fl = np.stack([rl * url, rl * ul * url + pl * nx, rl * vl * url + pl * ny, el * url + pl * unl])
    fr = np.stack([rr * urr, rr * ur * urr + pr * nx, rr * vr * urr + pr * ny, er * urr + pr * unr])

    sl = np.sqrt(rl)
    sr = np.sqrt(rr)
    wl = sl / (sl + sr)
    wr = sr / (sl + sr)
    rho = sl * sr
    u = wl * ul + wr * ur
    v = wl * vl + wr * vr
    h = wl * hl + wr * hr
    q2 = u * u + v * v
    c2 = g1 * (h - 0.5 * q2)
    c = np.sqrt(c2)
    un = u * nx + v * ny
    unrel = un - vgn

    drho = rr - rl
    du = ur - ul
    dv = vr - vl
    dp = pr - pl
    dun = du * nx + dv * ny

    delta = options.abs_smoothing * c
    lam_m = _smooth_abs(unrel - c, delta)
    lam_0 = _smooth_abs(unrel, delta)
    lam_p = _smooth_abs(unrel + c, delta)

    if options.low_mach_fix:
        mrel2 = ((u - gx) ** 2 + (v - gy) ** 2) / c2
        z = np.sqrt(mrel2 + (options.mach_floor * mach_inf) ** 2)
        z = np.where(np.real(z) < 1.0, z, 1.0)
    else:
        z = 1.0

    a_m = lam_m * (dp - rho * c * z * dun) / (2.0 * c2)
    a_p = lam_p * (dp + rho * c * z * dun) / (2.0 * c2)
    a_0 = lam_0 * (drho - dp / c2)
    a_s = lam_0 * rho

    diss = np.stack(
        [
            a_m + a_0 + a_p,
            a_m * (u - c * nx) + a_0 * u + a_s * (du - dun * nx) + a_p * (u + c * nx),
            a_m * (v - c * ny) + a_0 * v + a_s * (dv - dun * ny) + a_p * (v + c * ny),
            a_m * (h - c * un)
            + a_0 * 0.5 * q2
            + a_s * (u * du + v * dv - un * dun)
            + a_p * (h + c * un),
        ]
    )
    return 0.5 * (fl + fr) - 0.5 * diss
