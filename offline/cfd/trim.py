"""Glideslope trim (paper III.C): theta0, T_c0 and M_c0 from the nonlinear CFD solution.

With the body at rest in the relative frame R (x aft, z up, rotated by theta0 from
the horizontal), the air arrives at the angle of attack ``alpha0 = theta0 - gamma0``
and eq. (2) at rest reads::

    0 = -T_c0 + m g sin(theta0) + f_x(alpha0)
    0 =         -m g cos(theta0) + f_z(alpha0)
    0 = M_c0 + T_c0 dz + M_aero(alpha0)

``f`` being the CFD loads (the 2-D section's times the span, or the 3-D wing's) plus
the parasite drag.  The z-balance is one equation in alpha0, solved by the secant
method on warm-started steady solves; the other two then give T_c0 and M_c0.  What
the trim needs of a CFD model is :class:`TrimSubject`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from offline.cfd.mesh import Mesh
from offline.cfd.steady import (
    Discretisation,
    SteadyOptions,
    SteadyResult,
    SteadySolver,
    sequenced_solve,
)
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
    problem: Discretisation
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


class TrimSubject(Protocol):
    """What the glideslope trim needs of a CFD model (2-D section or 3-D wing): the
    residual at an angle of attack, a first steady solve from nothing, the CFD loads on
    the whole aircraft in SI, the parasite drag, and the rigid-body numbers."""

    weight: float  # N
    dz_thrust: float  # m, thrust line below the c.g.
    lift_slope_guess: float  # N / rad, first secant step

    def problem(self, alpha: float) -> Discretisation: ...
    def first_solve(self, alpha: float, solver: SteadySolver) -> SteadyResult: ...
    def cfd_loads(self, problem: Discretisation, w: np.ndarray) -> np.ndarray: ...
    def parasite(self, alpha: float) -> np.ndarray: ...


@dataclass(frozen=True)
class Section2DTrim:
    """The 2-D section scaled by the span (strip model) as a :class:`TrimSubject`."""

    mesh: Mesh
    uav: UAVParams
    flight: FlightCondition
    flux: FluxOptions

    @property
    def weight(self) -> float:
        return self.uav.mass * self.uav.gravity

    @property
    def dz_thrust(self) -> float:
        return self.uav.dz_thrust

    @property
    def lift_slope_guess(self) -> float:
        """Joukowski's 2 pi (1 + 0.77 t/c) times q S."""
        qs = self.flight.dynamic_pressure * self.uav.wing_area
        return 2.0 * np.pi * (1.0 + 0.77 * self.mesh.spec.thickness) * qs

    def problem(self, alpha: float) -> EulerResidual:
        return make_problem(self.mesh, self.uav, self.flight, alpha, self.flux)

    def first_solve(self, alpha: float, solver: SteadySolver) -> SteadyResult:
        return sequenced_solve(
            lambda m: make_problem(m, self.uav, self.flight, alpha, self.flux), self.mesh, solver
        )

    def cfd_loads(self, problem: EulerResidual, w: np.ndarray) -> np.ndarray:
        return dimensional_loads(problem, w, self.uav, self.flight)

    def parasite(self, alpha: float) -> np.ndarray:
        return parasite_drag(self.uav, self.flight, alpha)


def trim(
    mesh: Mesh,
    uav: UAVParams,
    flight: FlightCondition,
    flux: FluxOptions | None = None,
    steady: SteadyOptions | None = None,
    alpha_tol: float = 1e-9,
    max_solves: int = 8,
) -> TrimResult:
    """Trim the 2-D section's UAV on the glideslope; raises :class:`TrimError` if it cannot."""
    subject = Section2DTrim(mesh, uav, flight, flux or FluxOptions())
    return trim_subject(subject, flight, steady, alpha_tol, max_solves)


def trim_subject(
    subject: TrimSubject,
    flight: FlightCondition,
    steady: SteadyOptions | None = None,
    alpha_tol: float = 1e-9,
    max_solves: int = 8,
) -> TrimResult:
    """Trim ``subject`` on the glideslope (module doc); raises :class:`TrimError`."""
    steady = steady or SteadyOptions()
    solver = SteadySolver(steady)
    weight = subject.weight

    def z_imbalance(alpha: float, w0: np.ndarray | None):
        problem = subject.problem(alpha)
        if w0 is None:
            result = subject.first_solve(alpha, solver)
        else:
            result = solver.solve(problem, w0=w0)
        cfd = subject.cfd_loads(problem, result.w)
        f = cfd.copy()
        f[:2] += subject.parasite(alpha)
        g = f[1] - weight * np.cos(alpha + flight.gamma0)
        log.info(
            "trim: alpha %.6f deg -> z imbalance %.3e N (%d Newton it)",
            np.degrees(alpha),
            g,
            result.iterations,
        )
        return g, problem, result, cfd, f

    slope = subject.lift_slope_guess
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
                "attached-flow range; check the vehicle's mass, wing area and span"
            )
        a0, g0 = a1, g1
        a1 = a2
        g1, p1, r1, c1, f1 = z_imbalance(a1, r1.w)
        solves += 1
    if abs(g1) > 1e-6 * weight:
        raise TrimError(f"trim did not converge: z imbalance {g1:.3e} N after {solves} solves")
    theta0 = a1 + flight.gamma0
    thrust0 = weight * np.sin(theta0) + f1[0]
    moment0 = -(thrust0 * subject.dz_thrust + f1[2])
    if thrust0 <= 0.0:
        raise TrimError(
            f"trim needs a thrust T_c0 = {thrust0:.2f} N <= 0 on this glideslope: increase "
            "the parasite drag (cd0) or make flight.gamma0_deg shallower"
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
