"""The UAV, its flight condition and the rigid-body data of paper eqs. (2) and (4).

Our vehicle is a documented flying wing of our own (the paper's mAEWing2 model is
not public): a NACA 0012 section of chord ``c`` whose 2-D section loads are scaled
by the span ``b`` (strip model, no 3-D correction), a thrust line ``dz_thrust``
below the centre of mass (so thrust pitches nose-up, eq. 2), and a parasite-drag
coefficient ``cd0`` for what the inviscid Euler model cannot see (skin friction,
gear, hook and speed brakes on approach).  The parasite drag acts through the
centre of mass along the air-relative velocity.  ``cd0 = 0.10`` is high for a clean
UAV (L/D about 2.7 on the glideslope) and chosen on purpose: a carrier approach is
flown power-on in a high-drag configuration, and it puts the trim thrust T_c0 above
100 N, so the thrust stays positive over the paper's ``|dT_c| <= 100 N`` input box.
Strip theory on the whole span overstates the lift slope of a real wing of aspect
ratio 7 (no 3-D correction); the section is what the CFD model resolves.

Glideslope: flight-path angle ``gamma0`` and speed ``v0`` (paper V: -3.5 deg,
30.48 m/s) in a standard sea-level atmosphere.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from offline.air import GAMMA, sound_speed
from rompc_core import nonlinear_aircraft


@dataclass(frozen=True)
class UAVParams:
    """Mass properties and geometry of the flying wing (SI)."""

    mass: float = 40.0  # kg
    inertia_y: float = 5.0  # kg m^2, pitch
    chord: float = 0.6  # m
    span: float = 4.2  # m, scales the section loads
    x_cg: float = 0.22  # centre of mass, fraction of chord aft of the leading edge
    dz_thrust: float = 0.05  # m, thrust line below the c.g. (positive: nose-up moment)
    cd0: float = 0.10  # parasite drag coefficient on the wing area
    gravity: float = 9.80665  # m/s^2

    def __post_init__(self) -> None:
        for name in ("mass", "inertia_y", "chord", "span", "gravity"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"uav.{name} must be a positive finite number, got {value}")
        if not 0.0 <= self.x_cg <= 1.0:
            raise ValueError(f"uav.x_cg must be a fraction of chord in [0, 1], got {self.x_cg}")
        if not np.isfinite(self.dz_thrust) or abs(self.dz_thrust) > self.chord:
            raise ValueError(
                f"uav.dz_thrust must be finite and at most one chord, got {self.dz_thrust}"
            )
        if not np.isfinite(self.cd0) or self.cd0 < 0.0:
            raise ValueError(f"uav.cd0 must be >= 0, got {self.cd0}")

    @property
    def wing_area(self) -> float:
        return self.chord * self.span

    @property
    def mass_matrix(self) -> np.ndarray:
        """``M`` of eq. (4)."""
        return np.diag([self.mass, self.mass, self.inertia_y])

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class FlightCondition:
    """Glideslope and atmosphere."""

    gamma0_deg: float = -3.5
    v0: float = 30.48  # m/s
    density: float = 1.225  # kg/m^3
    temperature: float = 288.15  # K

    def __post_init__(self) -> None:
        if not np.isfinite(self.gamma0_deg) or abs(self.gamma0_deg) >= 30.0:
            raise ValueError(f"flight.gamma0_deg must be within +-30 deg, got {self.gamma0_deg}")
        for name in ("v0", "density", "temperature"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"flight.{name} must be a positive finite number, got {value}")
        if self.mach >= 1.0:
            raise ValueError(
                f"flight.v0 = {self.v0} m/s gives Mach {self.mach:.3f}: the model needs "
                "subsonic flight (Mach < 1)"
            )

    @property
    def gamma0(self) -> float:
        return float(np.radians(self.gamma0_deg))

    @property
    def sound_speed(self) -> float:
        return sound_speed(self.temperature, GAMMA)

    @property
    def mach(self) -> float:
        return self.v0 / self.sound_speed

    @property
    def dynamic_pressure(self) -> float:
        return 0.5 * self.density * self.v0**2

    def as_dict(self) -> dict:
        return asdict(self)


def parasite_drag(
    uav: UAVParams, flight: FlightCondition, alpha: float, body_velocity: np.ndarray | None = None
) -> np.ndarray:
    """Parasite drag force ``[f_x, f_z]`` (N) on the body in the relative frame.

    ``D = rho S cd0 |V_rel| V_rel / 2`` with ``V_rel = V0 [cos a, sin a] - p_dot`` the air
    velocity relative to the body (x aft, z up): :func:`rompc_core.nonlinear_aircraft.
    parasite_drag`, the nonlinear plant's, with this UAV's numbers.
    """
    air = flight.v0 * np.array([np.cos(alpha), np.sin(alpha)])
    body = np.zeros(2) if body_velocity is None else body_velocity
    return nonlinear_aircraft.parasite_drag(parasite_constant(uav, flight), air, body)


def parasite_constant(uav: UAVParams, flight: FlightCondition) -> float:
    """``k = rho S cd0 / 2`` of :func:`parasite_drag` (kg/m)."""
    return 0.5 * flight.density * uav.wing_area * uav.cd0


def parasite_drag_rate_derivative(
    uav: UAVParams, flight: FlightCondition, alpha: float
) -> np.ndarray:
    """``d[f_x, f_z]/d[p_x_dot, p_z_dot]`` of :func:`parasite_drag` at rest (2 x 2)."""
    air = flight.v0 * np.array([np.cos(alpha), np.sin(alpha)])
    k = parasite_constant(uav, flight)
    return nonlinear_aircraft.parasite_drag_derivative(k, air, np.zeros(2))
