"""The 3-D wing's CFD stage: O-H mesh -> steady solve and glideslope trim -> eqs. (3)-(4).

The same stage as the 2-D section's (:mod:`offline.cfd.build`), on the mAEWing2 half
span (:mod:`offline.cfd3d.mesh`, :mod:`rompc_core.euler.residual3d`): the trim of
:func:`offline.cfd.trim.trim_subject` with :class:`Wing3DTrim`, the operators assembled
by :func:`offline.cfd.linearise.assemble_linear_model` from exact 3-D derivatives
(:mod:`rompc_core.euler.derivatives3d`), cached by the configuration and the code's digest.

The vehicle is :class:`offline.wing3d.vehicle.FlyingWing` (mass, pitch inertia and c.g.
from the public sources of docs/wing3d.md); the thrust line is the fans' axis, above
the c.g. (``dz_thrust = z_cg - z_thrust < 0``: thrust pitches nose-down).  What the
inviscid model cannot see (skin friction, the approach configuration's drag) is the
parasite drag ``cd0`` on the wing area, through the c.g. along the air-relative
velocity, as on the 2-D section (:mod:`offline.uav`).  ``cd0`` is our choice (no public
number): docs/wing3d.md derives it from the paper's trim thrust.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from offline import __version__
from offline.artifacts import code_digest, config_hash
from offline.cfd.build import finish_model, load_cached_model, log_trim
from offline.cfd.linearise import LinearAeroModel, assemble_linear_model
from offline.cfd.steady import SteadyOptions, SteadyResult, SteadySolver
from offline.cfd.trim import TrimResult, trim_subject
from offline.cfd3d.mesh import Mesh3D, Mesh3DSpec, build_mesh3d
from offline.uav import FlightCondition
from offline.wing3d.vehicle import FlyingWing
from rompc_core import nonlinear_aircraft
from rompc_core.euler.derivatives3d import nondimensional_derivatives_3d
from rompc_core.euler.flux import FluxOptions
from rompc_core.euler.residual import FlowCondition
from rompc_core.euler.residual3d import EulerResidual3D

log = logging.getLogger(__name__)

#: parasite drag coefficient on the wing area (docs/wing3d.md, "Drag")
DEFAULT_CD0 = 0.15


#: every source the build imports (tests/test_cache_sources.py checks that none is
#: missing); not the report's checks (``verify.py``) or the panel method
SOURCES = (
    "cfd3d/build.py",
    "cfd3d/mesh.py",
    "cfd/build.py",
    "cfd/linearise.py",
    "cfd/mesh.py",
    "cfd/steady.py",
    "cfd/trim.py",
    "cfd/storage.py",
    "wing3d/*.py",
    "theory/vortex_lattice.py",
    "uav.py",
    "air.py",
    "rompc_core:sparse_lu.py",
    "rompc_core:nonlinear_aircraft.py",
    "rompc_core:euler/*.py",
    "rompc_core:bundle.py",
    "rompc_core:files.py",
    "rompc_core:vehicle.py",
)


def source_digest() -> str:
    """Digest of the sources that make the 3-D model (any change invalidates caches)."""
    return code_digest(*SOURCES)


@dataclass(frozen=True)
class Wing3DOptions:
    """The ``wing3d`` configuration section: what the wing's data do not fix."""

    cd0: float = DEFAULT_CD0

    def __post_init__(self) -> None:
        if not math.isfinite(self.cd0) or not 0.0 <= self.cd0 <= 1.0:
            raise ValueError(f"wing3d.cd0 must be in [0, 1], got {self.cd0}")


#: The wing's steady tolerance. Its residual's roundoff floor on the default mesh is
#: about 1e-11 of the free stream's (chord steps stall at 1.0-1.7e-11, a fresh Newton
#: step reaches 0.9e-11), so the shared 1e-11 cost every trim solve after the first a
#: factorisation that only moved the residual along that floor; at 1e-10 the trim ends
#: on chord steps, three factorisations fewer, its force imbalance 2e-8 N of a 171 N
#: weight (docs/cfd.md section 20).
WING_STEADY = SteadyOptions(rel_tol=1e-10)


@dataclass(frozen=True)
class Wing3DConfig:
    """Everything that determines the 3-D model (and so its cache key)."""

    mesh: Mesh3DSpec = field(default_factory=Mesh3DSpec)
    flux: FluxOptions = field(default_factory=FluxOptions)
    steady: SteadyOptions = WING_STEADY
    flight: FlightCondition = field(default_factory=FlightCondition)
    cd0: float = DEFAULT_CD0
    vehicle: FlyingWing = field(default_factory=FlyingWing)

    def __post_init__(self) -> None:
        Wing3DOptions(self.cd0)  # validates it

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Wing3DTrim:
    """The half-span model of the whole aircraft as a :class:`offline.cfd.trim.TrimSubject`."""

    mesh: Mesh3D
    wing: FlyingWing
    flight: FlightCondition
    flux: FluxOptions
    cd0: float

    @property
    def weight(self) -> float:
        return self.wing.mass * self.wing.gravity

    @property
    def dz_thrust(self) -> float:
        return self.wing.z_cg - self.wing.z_thrust

    @property
    def lift_slope_guess(self) -> float:
        """``2 pi A / (A + 2)`` (per rad, the low-aspect-ratio lifting line) times ``q S``."""
        a = self.wing.aspect_ratio
        return 2.0 * np.pi * a / (a + 2.0) * self.flight.dynamic_pressure * self.wing.area

    @property
    def length(self) -> float:
        return self.wing.mac

    def problem(self, alpha: float) -> EulerResidual3D:
        return EulerResidual3D(
            mesh=self.mesh,
            flow=FlowCondition(mach=self.flight.mach, alpha=alpha),
            centre=np.array([self.wing.x_cg, self.wing.z_cg]),
            options=self.flux,
            length=self.length,
        )

    def first_solve(self, alpha: float, solver: SteadySolver) -> SteadyResult:
        return solver.solve(self.problem(alpha))

    def load_scale(self) -> np.ndarray:
        """Solver loads -> N, N, N m: ``rho c^2 L^2`` and ``rho c^2 L^3``."""
        f = self.flight.density * self.flight.sound_speed**2 * self.length**2
        return np.diag([f, f, f * self.length])

    def cfd_loads(self, problem: EulerResidual3D, w: np.ndarray) -> np.ndarray:
        return self.load_scale() @ problem.loads(w)

    def parasite_constant(self) -> float:
        """``k = rho S cd0 / 2`` of the parasite drag ``k |v| v`` (N s^2 / m^2)."""
        return 0.5 * self.flight.density * self.wing.area * self.cd0

    def _air(self, alpha: float) -> np.ndarray:
        return self.flight.v0 * np.array([np.cos(alpha), np.sin(alpha)])

    def parasite(self, alpha: float) -> np.ndarray:
        return nonlinear_aircraft.parasite_drag(
            self.parasite_constant(), self._air(alpha), np.zeros(2)
        )

    def parasite_rate(self, alpha: float) -> np.ndarray:
        return nonlinear_aircraft.parasite_drag_derivative(
            self.parasite_constant(), self._air(alpha), np.zeros(2)
        )

    @property
    def mass_matrix(self) -> np.ndarray:
        return np.diag([self.wing.mass, self.wing.mass, self.wing.inertia_y])


def linearise_wing3d(subject: Wing3DTrim, trim_result: TrimResult) -> LinearAeroModel:
    """:class:`LinearAeroModel` of the 3-D wing at the trim of ``trim_result``."""
    problem = trim_result.problem
    d = nondimensional_derivatives_3d(problem, trim_result.steady.w)
    spec = subject.mesh.spec
    meta = {
        "model": "wing3d",
        "mesh_level": spec.level,
        "n_cfd": problem.n_state,
        "farfield_mac": spec.farfield_mac,
        "outer_cells": spec.outer_cells,
        "farfield_radius_mac": subject.mesh.farfield_radius / subject.mesh.wing.mac,
        "vehicle": dataclasses.asdict(subject.wing),
        "cd0": subject.cd0,
        "dz_thrust_m": subject.dz_thrust,
        "ordering": "interleaved: 5 * ((i * nj + j) * nk + k) + v, v = rho, rho u, rho v, "
        "rho w, rho E",
    }
    return assemble_linear_model(
        problem,
        d,
        trim_result,
        subject.flight,
        length=subject.length,
        dimension=3,
        load_scale=subject.load_scale(),
        mass_matrix=subject.mass_matrix,
        dz_thrust=subject.dz_thrust,
        parasite_rate=subject.parasite_rate(trim_result.alpha0),
        meta=meta,
    )


@dataclass
class Wing3DBuild:
    config: Wing3DConfig
    mesh: Mesh3D
    model: LinearAeroModel
    stage_seconds: dict[str, float]
    cached: bool

    def subject(self) -> Wing3DTrim:
        c = self.config
        return Wing3DTrim(self.mesh, c.vehicle, c.flight, c.flux, c.cd0)

    def problem(self) -> EulerResidual3D:
        """The nonlinear residual at the trim flow condition."""
        return self.subject().problem(float(self.model.meta["alpha0_rad"]))

    def trim_state(self) -> np.ndarray:
        return self.problem().to_field(self.model.w0)


def wing3d_cache_key(config: Wing3DConfig) -> str:
    return config_hash("cfd3d", source_digest(), __version__, config.as_dict())


def build_wing3d_model(config: Wing3DConfig, cache_dir: str | Path | None = None) -> Wing3DBuild:
    """Build (or load from ``cache_dir``) the linear aerodynamic model of the 3-D wing."""
    t0 = time.perf_counter()
    mesh = build_mesh3d(config.mesh, config.vehicle)
    times = {"mesh": time.perf_counter() - t0}
    key = wing3d_cache_key(config)
    path = Path(cache_dir) / f"cfd3d-{key}.npz" if cache_dir else None
    cached = load_cached_model(path, "cfd3d")
    if cached is not None:
        return Wing3DBuild(config, mesh, cached, times, cached=True)
    log.info("cfd3d: mesh level %d, n_cfd = %d", config.mesh.level, mesh.n_cfd)
    subject = Wing3DTrim(mesh, config.vehicle, config.flight, config.flux, config.cd0)
    t = time.perf_counter()
    trim_result = trim_subject(subject, config.flight, config.steady)
    times["steady_and_trim"] = time.perf_counter() - t
    log_trim("cfd3d", trim_result, times["steady_and_trim"])
    t = time.perf_counter()
    model = linearise_wing3d(subject, trim_result)
    times["linearise"] = time.perf_counter() - t
    finish_model(model, key, trim_result, times, path)
    return Wing3DBuild(config, mesh, model, times, cached=False)
