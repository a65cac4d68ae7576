"""Upwind numerical flux: Roe's approximate Riemann solver in ALE form with a low-Mach fix
(2-D and 3-D: any number of velocity components).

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
    grid_normal_speed: np.ndarray | None = None,
) -> np.ndarray:
    """ALE Roe flux per unit face area from left to right primitive states, in 2-D or 3-D.

    ``ql``, ``qr``: primitives ``[rho, u_1 .. u_d, p]`` (axis 0, ``d`` = 2 or 3);
    ``normal``: unit normal (d, ...) from left to right; ``grid_velocity``: face velocity
    (d, ...); ``grid_normal_speed``: the face's normal speed ``v_g.n`` if it is not
    ``grid_velocity . normal`` (a warped face of a rotating 3-D mesh, whose exact swept
    volume is ``v(x_f).S + omega.M``).  Returns ``F.n - w (v_g.n) - |A| dw / 2`` as a
    (d + 2, ...) array.
    """
    dim = len(normal)
    if ql.shape[0] != dim + 2 or len(grid_velocity) != dim:
        raise ValueError(
            f"roe_flux: states need {dim + 2} primitives and the grid velocity {dim} "
            f"components for a {dim}-D normal, got {ql.shape[0]} and {len(grid_velocity)}"
        )
    n = list(normal)
    g = list(grid_velocity)
    vgn = sum(gd * nd for gd, nd in zip(g, n)) if grid_normal_speed is None else grid_normal_speed
    rl, pl = ql[0], ql[-1]
    rr, pr = qr[0], qr[-1]
    vl = list(ql[1:-1])
    vr = list(qr[1:-1])
    g1 = gamma - 1.0

    el = pl / g1 + 0.5 * rl * sum(a * a for a in vl)
    er = pr / g1 + 0.5 * rr * sum(a * a for a in vr)
    hl = (el + pl) / rl
    hr = (er + pr) / rr
    unl = sum(a * nd for a, nd in zip(vl, n))
    unr = sum(a * nd for a, nd in zip(vr, n))
    url = unl - vgn
    urr = unr - vgn

    fl = [rl * url] + [rl * a * url + pl * nd for a, nd in zip(vl, n)] + [el * url + pl * unl]
    fr = [rr * urr] + [rr * a * urr + pr * nd for a, nd in zip(vr, n)] + [er * urr + pr * unr]

    sl = np.sqrt(rl)
    sr = np.sqrt(rr)
    wl = sl / (sl + sr)
    wr = sr / (sl + sr)
    rho = sl * sr
    vel = [wl * a + wr * b for a, b in zip(vl, vr)]
    h = wl * hl + wr * hr
    q2 = sum(a * a for a in vel)
    c2 = g1 * (h - 0.5 * q2)
    c = np.sqrt(c2)
    un = sum(a * nd for a, nd in zip(vel, n))
    unrel = un - vgn

    drho = rr - rl
    dvel = [b - a for a, b in zip(vl, vr)]
    dp = pr - pl
    dun = sum(a * nd for a, nd in zip(dvel, n))

    delta = options.abs_smoothing * c
    lam_m = _smooth_abs(unrel - c, delta)
    lam_0 = _smooth_abs(unrel, delta)
    lam_p = _smooth_abs(unrel + c, delta)

    if options.low_mach_fix:
        mrel2 = sum((a - gd) ** 2 for a, gd in zip(vel, g)) / c2
        z = np.sqrt(mrel2 + (options.mach_floor * mach_inf) ** 2)
        z = np.where(np.real(z) < 1.0, z, 1.0)
    else:
        z = 1.0

    a_m = lam_m * (dp - rho * c * z * dun) / (2.0 * c2)
    a_p = lam_p * (dp + rho * c * z * dun) / (2.0 * c2)
    a_0 = lam_0 * (drho - dp / c2)
    a_s = lam_0 * rho

    diss = (
        [a_m + a_0 + a_p]
        + [
            a_m * (a - c * nd) + a_0 * a + a_s * (da - dun * nd) + a_p * (a + c * nd)
            for a, da, nd in zip(vel, dvel, n)
        ]
        + [
            a_m * (h - c * un)
            + a_0 * 0.5 * q2
            + a_s * (sum(a * da for a, da in zip(vel, dvel)) - un * dun)
            + a_p * (h + c * un)
        ]
    )
    return np.stack([0.5 * (a + b) - 0.5 * d for a, b, d in zip(fl, fr, diss)])
