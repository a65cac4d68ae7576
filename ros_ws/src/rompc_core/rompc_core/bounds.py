"""The constraint boxes Z, U and the disturbance and noise boxes (paper V).

SI units with angles in degrees in the fields (names ending in ``_deg``), radians from
the accessors. Defaults are the paper's values.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rompc_core.vehicle import RIGID_STATES

ANGULAR = (False, False, True, False, False, True)


def _rigid_vector(obj) -> np.ndarray:
    """The six rigid-body entries of ``obj`` (fields named as RIGID_STATES, angles with a
    ``_deg`` suffix) in SI units and radians."""
    return np.array(
        [
            np.radians(getattr(obj, f"{n}_deg")) if angular else getattr(obj, n)
            for n, angular in zip(RIGID_STATES, ANGULAR, strict=True)
        ],
        dtype=float,
    )


def check_positive(section: str, obj, names) -> None:
    """Raise ValueError naming ``section.name`` unless each field is positive and finite."""
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"{section}.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class ConstraintBounds:
    """Boxes Z and U (paper V), SI units with angles in degrees; symmetric."""

    dp_x: float = 50.0
    dp_z: float = 10.0
    dtheta_deg: float = 10.0
    dp_x_dot: float = 20.0
    dp_z_dot: float = 5.0
    dtheta_dot_deg: float = 10.0
    dT_c: float = 100.0
    dM_c: float = 50.0
    burn_in_position: float = 500.0  # relaxed |dp_x|, |dp_z| for the error bounds only

    def __post_init__(self) -> None:
        check_positive("constraints", self, tuple(asdict(self)))

    @property
    def state(self) -> np.ndarray:
        """Bounds of the six rigid-body states (SI, rad)."""
        return _rigid_vector(self)

    @property
    def input(self) -> np.ndarray:
        return np.array([self.dT_c, self.dM_c])

    @property
    def state_burn_in(self) -> np.ndarray:
        """State bounds with the integrator positions relaxed (paper V.B)."""
        z = self.state.copy()
        z[:2] = np.maximum(z[:2], self.burn_in_position)
        return z


@dataclass(frozen=True)
class DisturbanceBounds:
    """|d| box of paper V (N, N, N m)."""

    d_x: float = 1.0
    d_z: float = 10.0
    d_theta: float = 0.1

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"disturbance.{name} must be >= 0, got {value!r}")

    @property
    def box(self) -> np.ndarray:
        return np.array([self.d_x, self.d_z, self.d_theta])


@dataclass(frozen=True)
class NoiseBounds:
    """|v| box of the rigid-body measurement (paper V), angles in degrees."""

    dp_x: float = 0.1
    dp_z: float = 0.1
    dtheta_deg: float = 0.5
    dp_x_dot: float = 0.1
    dp_z_dot: float = 0.1
    dtheta_dot_deg: float = 1.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"noise.{name} must be >= 0, got {value!r}")

    @property
    def box(self) -> np.ndarray:
        return _rigid_vector(self)
