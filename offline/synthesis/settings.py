"""Settings of the synthesis stages (paper IV-V), one frozen dataclass per config section.

Defaults are the paper's values (section V): constraint boxes, disturbance and noise
bounds, weights, dt = 0.05 s, N = 20, tau = 1000.  Angles are given in degrees in the
configuration (keys ending in ``_deg``) and converted to radians by the accessors.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rompc_core.bounds import ConstraintBounds, DisturbanceBounds, NoiseBounds, check_positive
from rompc_core.vehicle import RIGID_STATES

# solvers of the error-bound LPs (offline.synthesis.tightening.RPartLP)
LP_SOLVERS = ("banded", "ipm", "simplex")
ROM_METHODS = ("bt", "frequency_pod")
# designs of K and L: the paper's LQR, or optimised for the tightening (gain_design.py)
GAIN_DESIGNS = ("lqr", "optimised")


@dataclass(frozen=True)
class ROMSettings:
    """Reduction (paper V.A): ``order`` fluid states, or 0 for the tail-sum criterion.

    ``method``: "bt", balanced truncation with low-rank ADI Gramians
    (:mod:`offline.reduction.balanced_truncation`), or "frequency_pod", the same
    truncation from frequency snapshots on dask (:mod:`offline.reduction.frequency_pod`,
    with the ``snapshot_*`` quadrature of its ``FrequencyQuadrature``).
    ``shift_reuse``: ADI steps per LU of a projection shift (``method = "bt"``;
    :mod:`offline.reduction.lr_adi`): 8 on the 2-D section, where an LU costs ~12
    solves; 32 on the 3-D wing, where it costs ~45 (docs/benchmarks.md).
    """

    order: int = 20
    tail_tol: float = 1e-3
    static_correction: bool = True
    method: str = "bt"
    shift_reuse: int = 8
    snapshot_omega_lo: float = 1e-2  # rad/s
    snapshot_omega_hi: float = 1e5  # rad/s
    snapshot_panels_per_decade: int = 1  # first panels, bisected until snapshot_tol holds
    snapshot_tol: float = 1e-2  # estimated HSV error of the panels' Gauss rule, relative
    snapshot_max_nodes: int = 1500

    def __post_init__(self) -> None:
        if self.order < 0:
            raise ValueError(f"rom.order must be >= 0 (0: by rom.tail_tol), got {self.order}")
        if not 0.0 < self.tail_tol < 1.0:
            raise ValueError(f"rom.tail_tol must be in (0, 1), got {self.tail_tol}")
        if self.method not in ROM_METHODS:
            raise ValueError(f"rom.method must be one of {ROM_METHODS}, got {self.method!r}")
        if (
            isinstance(self.shift_reuse, bool)
            or not isinstance(self.shift_reuse, int)
            or self.shift_reuse < 1
        ):
            raise ValueError(
                f"rom.shift_reuse must be a positive integer (ADI steps per LU), got "
                f"{self.shift_reuse!r}"
            )
        self.quadrature()  # checks the snapshot_* values

    def quadrature(self):
        """The frequency quadrature of ``method = "frequency_pod"``."""
        from offline.reduction.frequency_pod import FrequencyQuadrature

        return FrequencyQuadrature(
            self.snapshot_omega_lo,
            self.snapshot_omega_hi,
            self.snapshot_panels_per_decade,
            self.snapshot_tol,
            self.snapshot_max_nodes,
        )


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
    # the error bounds over the nominal's own (tightened) box, offline.synthesis.
    # nominal_box: 0 = over the original boxes (the paper's); 1 reuses the LPs'
    # multipliers (no LP more); each round after the first re-solves the 40 LPs
    nominal_box_rounds: int = 1
    q_dp_x: float = 10.0
    q_dp_z: float = 10.0
    q_dtheta: float = 1000.0
    q_dp_x_dot: float = 100.0
    q_dp_z_dot: float = 100.0
    q_dtheta_dot: float = 100.0
    q_fluid: float = 1e-3
    r_thrust: float = 1.0
    r_moment: float = 1.0
    # K and L (offline.synthesis.gain_design): "lqr" (paper V.B) or "optimised" (the
    # trust-region search that lowers the sum of normalised bounds from the LQR design)
    gain_design: str = "lqr"
    gain_iterations: int = 4  # trust-region steps, each with one exact bound (40 LPs)
    gain_trust_radius: float = 1.0  # in the log weights (a factor e) and 0.1 1/s shifts
    gain_max_row_increase: float = 0.05  # no row more than this above its LQR bound
    gain_evaluations: int = 300  # model evaluations per trust-region step
    # L sees the wind (docs/landing.md section 3): the Dryden gust of this W20 (kt) at
    # this altitude (m) as process noise of the Kalman design; 0 = the paper's L
    estimator_gust_w20_knots: float = 0.0
    estimator_gust_altitude_m: float = 30.0

    def __post_init__(self) -> None:
        check_positive("control", self, ("dt", "q_fluid", "r_thrust", "r_moment"))
        check_positive("control", self, ("gain_trust_radius", "estimator_gust_altitude_m"))
        if not (np.isfinite(self.estimator_gust_w20_knots) and self.estimator_gust_w20_knots >= 0):
            raise ValueError(
                "control.estimator_gust_w20_knots must be a wind speed >= 0 kt, got "
                f"{self.estimator_gust_w20_knots}"
            )
        if self.gain_design not in GAIN_DESIGNS:
            raise ValueError(
                f"control.gain_design must be one of {GAIN_DESIGNS}, got {self.gain_design!r}"
            )
        if not 0.0 <= self.gain_max_row_increase < 1.0:
            raise ValueError(
                f"control.gain_max_row_increase must be in [0, 1), got {self.gain_max_row_increase}"
            )
        for name in ("substeps", "horizon", "tau", "gain_iterations", "gain_evaluations"):
            if getattr(self, name) < 1:
                raise ValueError(f"control.{name} must be a positive integer")
        for name in RIGID_STATES:
            if getattr(self, f"q_{name}") < 0.0:
                raise ValueError(f"control.q_{name} must be >= 0")
        if self.lp_solver not in LP_SOLVERS:
            raise ValueError(
                f"control.lp_solver must be one of {LP_SOLVERS}, got {self.lp_solver!r}"
            )
        rounds = self.nominal_box_rounds
        if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 0:
            raise ValueError(f"control.nominal_box_rounds must be an integer >= 0, got {rounds!r}")

    @property
    def substep(self) -> float:
        return self.dt / self.substeps

    @property
    def q_rigid(self) -> tuple[float, ...]:
        return tuple(getattr(self, f"q_{name}") for name in RIGID_STATES)

    @property
    def r_input(self) -> np.ndarray:
        return np.diag([self.r_thrust, self.r_moment])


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
