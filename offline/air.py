"""Air as a calorically perfect gas: the constants the flight condition and the CFD share."""

from __future__ import annotations

import numpy as np

from rompc_core.euler.gas import GAMMA

GAS_CONSTANT_AIR = 287.05  # J / (kg K)


def sound_speed(temperature: float, gamma: float = GAMMA) -> float:
    """Speed of sound of air in m/s at ``temperature`` kelvin."""
    return float(np.sqrt(gamma * GAS_CONSTANT_AIR * temperature))
