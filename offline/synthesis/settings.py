"""Settings of the synthesis stages (paper IV-V), one frozen dataclass per config section.

Defaults are the paper's values (section V): constraint boxes, disturbance and noise
bounds, weights, dt = 0.05 s, N = 20, tau = 1000.  Angles are given in degrees in the
configuration (keys ending in ``_deg``) and converted to radians by the accessors.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

RIGID_NAMES = ("dp_x", "dp_z", "dtheta", "dp_x_dot", "dp_z_dot", "dtheta_dot")
INPUT_NAMES = ("dT_c", "dM_c")
ANGULAR = (False, False, True, False, False, True)
# solvers of the error-bound LPs (offline.synthesis.tightening.RPartLP)
LP_SOLVERS = ("banded", "ipm", "simplex")


def _rigid_vector(obj) -> np.ndarray:
    """The six rigid-body entries of ``obj`` (fields named as RIGID_NAMES, angles with a
    ``_deg`` suffix) in SI units and radians."""
    return np.array(
        [
            np.radians(getattr(obj, f"{n}_deg")) if angular else getattr(obj, n)
            for n, angular in zip(RIGID_NAMES, ANGULAR, strict=True)
        ],
        dtype=float,
    )


def _positive(section: str, obj, names) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not np.isfinite(value) or value <= 0.0:
            raise ValueError(f"{section}.{name} must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class ROMSettings:
    """Reduction (paper V.A): ``order`` fluid states, or 0 for the tail-sum criterion."""

    order: int = 20
    tail_tol: float = 1e-3
    static_correction: bool = True

    def __post_init__(self) -> None:
        if self.order < 0:
            raise ValueError(f"rom.order must be >= 0 (0: by rom.tail_tol), got {self.order}")
        if not 0.0 < self.tail_tol < 1.0:
            raise ValueError(f"rom.tail_tol must be in (0, 1), got {self.tail_tol}")


@dataclass(frozen=True)
class ControlSettings:
    """MPC and error-bound timing (paper IV.B, V.B-C) and the weights of eq. (11)."""

    dt: float = 0.05  # MPC / ZOH step
    substeps: int = 5  # plant, estimator and control law run at dt / substeps
    horizon: int = 20  # N
    tau: int = 1000  # error-bound horizon in MPC steps
    # error bounds at every 0.01 s substep (one LP per offset, 5x the LPs); False bounds
    # the MPC sample times only, which leaves the motion between samples uncovered
    intersample_bounds: bool = True
    lp_solver: str = "banded"  # error-bound LPs: "banded" (own IPM), "ipm" or "simplex" (HiGHS)
    q_dp_x: float = 10.0
    q_dp_z: float = 10.0
    q_dtheta: float = 1000.0
    q_dp_x_dot: float = 100.0
    q_dp_z_dot: float = 100.0
    q_dtheta_dot: float = 100.0
    q_fluid: float = 1e-3
    r_thrust: float = 1.0
    r_moment: float = 1.0

    def __post_init__(self) -> None:
        _positive("control", self, ("dt", "q_fluid", "r_thrust", "r_moment"))
        for name in ("substeps", "horizon", "tau"):
            if getattr(self, name) < 1:
                raise ValueError(f"control.{name} must be a positive integer")
        for name in RIGID_NAMES:
            if getattr(self, f"q_{name}") < 0.0:
                raise ValueError(f"control.q_{name} must be >= 0")
        if self.lp_solver not in LP_SOLVERS:
            raise ValueError(
                f"control.lp_solver must be one of {LP_SOLVERS}, got {self.lp_solver!r}"
            )

    @property
    def substep(self) -> float:
        return self.dt / self.substeps

    @property
    def q_rigid(self) -> tuple[float, ...]:
        return tuple(getattr(self, f"q_{name}") for name in RIGID_NAMES)

    @property
    def r_input(self) -> np.ndarray:
        return np.diag([self.r_thrust, self.r_moment])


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
        _positive("constraints", self, tuple(asdict(self)))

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


@dataclass(frozen=True)
class SynthesisConfig:
    """Everything downstream of the CFD model."""

    rom: ROMSettings = ROMSettings()
    control: ControlSettings = ControlSettings()
    constraints: ConstraintBounds = ConstraintBounds()
    disturbance: DisturbanceBounds = DisturbanceBounds()
    noise: NoiseBounds = NoiseBounds()

    def as_dict(self) -> dict:
        return asdict(self)
