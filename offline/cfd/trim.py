"""Glideslope trim (paper III.C): theta0, T_c0 and M_c0 from the nonlinear CFD solution.

With the body at rest in the relative frame R (x aft, z up, rotated by theta0 from
the horizontal), the air arrives at the angle of attack ``alpha0 = theta0 - gamma0``
and eq. (2) at rest reads::

    0 = -T_c0 + m g sin(theta0) + f_x(alpha0)
    0 =         -m g cos(theta0) + f_z(alpha0)
    0 = M_c0 + T_c0 dz + M_aero(alpha0)

``f`` being the CFD section loads times the span plus the parasite drag.  The
z-balance is one equation in alpha0, solved by the secant method on warm-started
steady solves; the other two then give T_c0 and M_c0.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from offline.cfd.mesh import Mesh
from offline.cfd.steady import SteadyOptions, SteadyResult, SteadySolver, sequenced_solve
from offline.uav import FlightCondition, UAVParams, parasite_drag
from rompc_core.euler.flux import FluxOptions
from rompc_core.euler.gas import Scales
from rompc_core.euler.residual import EulerResidual, FlowCondition

log = logging.getLogger(__name__)


class TrimError(RuntimeError):
    """No admissible glideslope equilibrium."""


@dataclass
class TrimResult:
    alpha0: float  # rad
    theta0: float  # rad
    thrust0: float  # N
    moment0: float  # N m
    loads: np.ndarray  # [f_x, f_z, M] aerodynamic (CFD + parasite), N and N m
    cfd_loads: np.ndarray  # CFD part only, N and N m
    problem: EulerResidual
    steady: SteadyResult
    solves: int
    z_residual: float  # N, remaining z-force imbalance


def scales(uav: UAVParams, flight: FlightCondition) -> Scales:
    return Scales(rho=flight.density, sound_speed=flight.sound_speed, chord=uav.chord)


def make_problem(
    mesh: Mesh, uav: UAVParams, flight: FlightCondition, alpha: float, flux: FluxOptions
) -> EulerResidual:
    return EulerResidual(
        mesh=mesh,
        flow=FlowCondition(mach=flight.mach, alpha=alpha),
        centre=np.array([uav.x_cg, 0.0]),
        options=flux,
    )


def dimensional_loads(
    problem: EulerResidual, w: np.ndarray, uav: UAVParams, flight: FlightCondition
) -> np.ndarray:
    """CFD loads ``[f_x, f_z, M]`` on the whole wing in N and N m."""
    sc = scales(uav, flight)
    nd = problem.loads(w)
    return (
        np.array([nd[0] * sc.force_per_span, nd[1] * sc.force_per_span, nd[2] * sc.moment_per_span])
        * uav.span
    )


def trim(
    mesh: Mesh,
    uav: UAVParams,
    flight: FlightCondition,
    flux: FluxOptions | None = None,
    steady: SteadyOptions | None = None,
    alpha_tol: float = 1e-9,
    max_solves: int = 8,
) -> TrimResult:
    """Trim the UAV on the glideslope; raises :class:`TrimError` if it cannot."""
    flux = flux or FluxOptions()
    steady = steady or SteadyOptions()
    solver = SteadySolver(steady)
    weight = uav.mass * uav.gravity

    def z_imbalance(alpha: float, w0: np.ndarray | None):
        problem = make_problem(mesh, uav, flight, alpha, flux)
        if w0 is None:
            result = sequenced_solve(
                lambda m: make_problem(m, uav, flight, alpha, flux), mesh, solver
            )
        else:
            result = solver.solve(problem, w0=w0)
        cfd = dimensional_loads(problem, result.w, uav, flight)
        f = cfd.copy()
        f[:2] += parasite_drag(uav, flight, alpha)
        g = f[1] - weight * np.cos(alpha + flight.gamma0)
        log.info(
            "trim: alpha %.6f deg -> z imbalance %.3e N (%d Newton it)",
            np.degrees(alpha),
            g,
            result.iterations,
        )
        return g, problem, result, cfd, f

    # First guess and first step from the Joukowski lift slope 2 pi (1 + 0.77 t/c).
    qs = flight.dynamic_pressure * uav.wing_area
    slope = 2.0 * np.pi * (1.0 + 0.77 * mesh.spec.thickness) * qs
    a0 = float(np.clip(weight / slope, -0.2, 0.2))
    g0, _, r0, _, _ = z_imbalance(a0, None)
    a1 = a0 - g0 / slope
    g1, p1, r1, c1, f1 = z_imbalance(a1, r0.w)
    solves = 2
    while abs(a1 - a0) > alpha_tol and abs(g1) > 1e-9 * weight and solves < max_solves:
        if g1 == g0:
            break
        a2 = a1 - g1 * (a1 - a0) / (g1 - g0)
        if not abs(a2) < np.radians(15.0):
            raise TrimError(
                f"trim: the required angle of attack {np.degrees(a2):.1f} deg is outside the "
                "attached-flow range; check uav.mass, uav.chord and uav.span"
            )
        a0, g0 = a1, g1
        a1 = a2
        g1, p1, r1, c1, f1 = z_imbalance(a1, r1.w)
        solves += 1
    if abs(g1) > 1e-6 * weight:
        raise TrimError(f"trim did not converge: z imbalance {g1:.3e} N after {solves} solves")
    theta0 = a1 + flight.gamma0
    thrust0 = weight * np.sin(theta0) + f1[0]
    moment0 = -(thrust0 * uav.dz_thrust + f1[2])
    if thrust0 <= 0.0:
        raise TrimError(
            f"trim needs a thrust T_c0 = {thrust0:.2f} N <= 0 on this glideslope: increase "
            "uav.cd0 or make flight.gamma0_deg shallower"
        )
    return TrimResult(
        alpha0=float(a1),
        theta0=float(theta0),
        thrust0=float(thrust0),
        moment0=float(moment0),
        loads=f1,
        cfd_loads=c1,
        problem=p1,
        steady=r1,
        solves=solves,
        z_residual=float(g1),
    )
