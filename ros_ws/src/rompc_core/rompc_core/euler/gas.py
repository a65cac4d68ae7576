"""Calorically perfect gas and the non-dimensionalisation of the flow solver.

The solver works in units of the free stream: density rho_inf = 1, speed of sound
c_inf = 1 and the chord L = 1, so p_inf = 1/gamma and |u_inf| = M_inf.  Time is
then measured in L / c_inf.  :class:`Scales` converts to SI.

Conservative state per cell: ``w = [rho, rho u, rho v, rho E]`` with the solver's
``x`` axis pointing aft and ``y`` axis pointing up (the relative frame R of the paper,
``y`` standing for ``z``).  All functions accept complex arrays (complex-step
differentiation, see :mod:`rompc_core.euler.jacobian`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GAMMA = 1.4  # ratio of specific heats of air (calorically perfect gas)


def primitive(w: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Conservative ``[rho, rho u_1 .. rho u_d, rho E]`` -> primitive ``[rho, u_1 .. u_d, p]``
    (axis 0; ``d`` = 2 or 3 velocity components)."""
    rho = w[0]
    vel = [m / rho for m in w[1:-1]]
    p = (gamma - 1.0) * (w[-1] - 0.5 * rho * sum(a * a for a in vel))
    return np.stack([rho, *vel, p])


def conservative(q: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Primitive ``[rho, u_1 .. u_d, p]`` -> conservative ``[rho, rho u_1 .. rho u_d, rho E]``."""
    rho, p = q[0], q[-1]
    vel = list(q[1:-1])
    energy = p / (gamma - 1.0) + 0.5 * rho * sum(a * a for a in vel)
    return np.stack([rho, *(rho * a for a in vel), energy])


def freestream_primitive(mach: float, alpha: float, gamma: float = GAMMA) -> np.ndarray:
    """Free stream ``[1, M cos(alpha), M sin(alpha), 1/gamma]`` in solver units.

    ``alpha`` is the angle of the oncoming flow above the body's x axis (which points
    aft), i.e. the angle of attack of the undisturbed body.
    """
    return np.array([1.0, mach * np.cos(alpha), mach * np.sin(alpha), 1.0 / gamma])


def freestream_primitive_3d(mach: float, alpha: float, gamma: float = GAMMA) -> np.ndarray:
    """Free stream ``[1, M cos(alpha), 0, M sin(alpha), 1/gamma]`` of the 3-D solver (x aft,
    y to starboard, z up; longitudinal flow, no sideslip)."""
    return np.array([1.0, mach * np.cos(alpha), 0.0, mach * np.sin(alpha), 1.0 / gamma])


@dataclass(frozen=True)
class Scales:
    """SI scales of the non-dimensional solver (density, speed of sound, chord)."""

    rho: float  # kg/m^3
    sound_speed: float  # m/s
    chord: float  # m

    @property
    def time(self) -> float:
        """Seconds per solver time unit, L / c_inf."""
        return self.chord / self.sound_speed

    @property
    def force_per_span(self) -> float:
        """Newton per metre of span per solver force unit, rho c^2 L."""
        return self.rho * self.sound_speed**2 * self.chord

    @property
    def moment_per_span(self) -> float:
        """Newton metre per metre of span per solver moment unit, rho c^2 L^2."""
        return self.rho * self.sound_speed**2 * self.chord**2
