"""The nonlinear aircraft: ALE Euler (paper eq. 1) coupled to the rigid body (eq. 2).

State in the FOM's deviation coordinates (eqs. 5-6), so that the nonlinear and the
linear plant start from, and are compared in, the same numbers::

    x = [xi, xi_dot, dw],   xi = [p_x, p_z, theta] (m, m, rad) in the relative frame R,
    w = w0 + dw             (interleaved, solver units; w0 the trim flow)

and the descriptor form ``E x' = g(x, u, d)`` with ``E = diag(I_3, M, A0)``::

    xi'      = xi_dot
    M xi_dot' = f_cfd(w, xi, xi_dot) + f_par(xi_dot) + f_grav + f_thr(T, theta)
                + [0, 0, M_c + T dz] + d
    A0 dw'   = -(L^d / t_s) F(w, S_xi xi, S_rate xi_dot)     (d = 2 or 3, below)

* ``F`` and ``f_cfd`` are the residual and the wall loads on the rigidly moved mesh,
  scaled to SI exactly as :mod:`offline.cfd.linearise` scales their derivatives
  (``S_xi = diag(1/L, 1/L, 1)``, ``S_rate = diag(1/c, 1/c, L/c)``, ``t_s = L/c``), of
  one of our two CFD models, chosen by the mesh's geometry:

  - the 2-D section (:class:`rompc_core.euler.geometry.CellGeometry`,
    :class:`rompc_core.euler.residual.EulerResidual`): ``L`` the chord, the c.g.
    ``x_cg`` chords aft of the leading edge on the chord line, loads per unit span
    times ``rho c^2 L`` (``rho c^2 L^2`` for the moment) times the span, and
    ``A0 = L^2 diag(areas)``;
  - the 3-D wing (:class:`rompc_core.euler.geometry3d.CellGeometry3D`,
    :class:`rompc_core.euler.residual3d.EulerResidual3D`): ``L`` the MAC, the c.g. at
    ``(x_cg, z_cg)`` metres in the mesh's frame, the whole aircraft's loads (both
    halves) times ``rho c^2 L^2`` (``rho c^2 L^3`` for the moment), and
    ``A0 = L^3 diag(volumes)`` (:mod:`offline.cfd3d.build`);
* R is inertial (it moves along the glideslope at constant V0, axes the body's at
  trim), so gravity is the constant ``m g [sin theta0, -cos theta0, 0]``;
* the thrust ``T = T_c0 + u_0`` acts along the body's nose, rotated by ``theta``:
  ``f_thr = T [-cos theta, sin theta]``, and its line ``dz`` below the c.g. adds the
  moment ``T dz``; ``M_c = M_c0 + u_1``;
* the parasite drag ``k |v| v`` with ``v = V0 [cos alpha0, sin alpha0] - p_dot`` the air
  velocity seen by the body (:func:`parasite_drag`, the one implementation that
  :mod:`offline.uav` also uses).

Nothing is linearised: large angles rotate the mesh, the thrust and the wall normals.
The derivative of ``g`` at ``x = 0, u = 0, d = 0`` is the linear FOM ``A`` of
:mod:`offline.fom` (tested to 1e-6 against a finite difference), and ``g(0, 0, 0)`` is
the trim's remaining imbalance (steady-solver and trim tolerance).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
import scipy.sparse as sp

from rompc_core.euler.derivatives import WALL_STENCIL, nondimensional_derivatives
from rompc_core.euler.derivatives3d import nondimensional_derivatives_3d
from rompc_core.euler.flux import FluxOptions
from rompc_core.euler.geometry import CellGeometry
from rompc_core.euler.geometry3d import CellGeometry3D
from rompc_core.euler.jacobian import colour_cells
from rompc_core.euler.residual import EulerResidual, FlowCondition
from rompc_core.euler.residual3d import EulerResidual3D
from rompc_core.vehicle import N_RIGID


def parasite_drag(k: float, air_velocity: np.ndarray, body_velocity: np.ndarray) -> np.ndarray:
    """Parasite drag ``[f_x, f_z]`` (N): ``k |v| v`` with ``v = air_velocity - body_velocity``
    the air relative to the body in R and ``k = rho S cd0 / 2`` (complex-analytic)."""
    v = np.asarray(air_velocity) - np.asarray(body_velocity)
    return k * np.sqrt(v @ v) * v


def parasite_drag_derivative(
    k: float, air_velocity: np.ndarray, body_velocity: np.ndarray
) -> np.ndarray:
    """``d parasite_drag / d body_velocity`` (2 x 2): ``-k (|v| I + v v^T / |v|)``."""
    v = np.asarray(air_velocity, dtype=float) - np.asarray(body_velocity, dtype=float)
    speed = float(np.sqrt(v @ v))
    return -k * (speed * np.eye(2) + np.outer(v, v) / speed)


@dataclass(frozen=True)
class AircraftConstants:
    """The numbers of the nonlinear model besides the mesh and the trim flow (SI, rad)."""

    mach: float
    alpha0: float  # trim angle of attack
    theta0: float  # trim pitch attitude of R
    thrust0: float  # T_c0
    moment0: float  # M_c0
    x_cg: float  # 2-D: chords aft of the leading edge; 3-D: m aft of the apex
    chord: float  # the solver's length L (m): the chord, or the 3-D wing's MAC
    span: float
    density: float
    sound_speed: float
    v0: float
    mass: float
    inertia_y: float
    dz_thrust: float
    gravity: float
    parasite_k: float  # rho S cd0 / 2
    z_cg: float = 0.0  # 3-D: m above the wing's plane (the 2-D section's c.g. is on its chord)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                msg = f"aircraft.{f.name} must be a number, got {value!r}"
                raise ValueError(msg)  # noqa: TRY004 (a configuration value error)
            if not np.isfinite(value):
                raise ValueError(f"aircraft.{f.name} must be finite, got {value}")
        for name in ("chord", "span", "density", "sound_speed", "v0", "mass", "inertia_y"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"aircraft.{name} must be positive, got {getattr(self, name)}")
        if self.parasite_k < 0.0:
            raise ValueError(f"aircraft.parasite_k must be >= 0, got {self.parasite_k}")

    def as_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @property
    def time_scale(self) -> float:
        """Seconds per solver time unit, ``t_s = L / c``."""
        return self.chord / self.sound_speed


class NonlinearAircraft:
    """``g(x, u, d)`` of the module docstring on one mesh, trim flow and set of constants."""

    def __init__(
        self,
        geometry: CellGeometry | CellGeometry3D,
        constants: AircraftConstants,
        w0: np.ndarray,
        flux: FluxOptions | None = None,
    ) -> None:
        self.constants = c = constants
        flow = FlowCondition(mach=c.mach, alpha=c.alpha0)
        L, a = c.chord, c.sound_speed
        if isinstance(geometry, CellGeometry3D):
            self.dimension = 3
            self.problem = EulerResidual3D(
                mesh=geometry,
                flow=flow,
                centre=np.array([c.x_cg, c.z_cg]),
                options=flux or FluxOptions(),
                length=L,
            )
            force = c.density * a**2 * L**2
        elif isinstance(geometry, CellGeometry):
            if c.z_cg != 0.0:
                raise ValueError(
                    f"aircraft.z_cg must be 0 for the 2-D section (its c.g. is on the chord), "
                    f"got {c.z_cg}"
                )
            self.dimension = 2
            self.problem = EulerResidual(
                mesh=geometry,
                flow=flow,
                centre=np.array([c.x_cg, 0.0]),
                options=flux or FluxOptions(),
            )
            force = c.density * a**2 * L * c.span
        else:
            raise TypeError(f"aircraft geometry must be a CellGeometry(3D), got {type(geometry)}")
        self.n_fluid = geometry.n_cfd
        w0 = np.asarray(w0, dtype=float).ravel()
        if w0.shape != (self.n_fluid,) or not np.all(np.isfinite(w0)):
            raise ValueError(f"aircraft.w0 must be {self.n_fluid} finite numbers, got {w0.shape}")
        self.w0 = w0
        self._s_xi = np.array([1.0 / L, 1.0 / L, 1.0])
        self._s_rate = np.array([1.0 / a, 1.0 / a, L / a])
        self._load_scale = np.array([force, force, force * L])
        measure = L**self.dimension
        self._fluid_scale = measure / c.time_scale
        self._air = c.v0 * np.array([np.cos(c.alpha0), np.sin(c.alpha0)])
        weight = c.mass * c.gravity
        self._gravity = np.array([weight * np.sin(c.theta0), -weight * np.cos(c.theta0), 0.0])
        self._mass = np.array([c.mass, c.mass, c.inertia_y])
        self.e_diagonal = np.concatenate(
            [np.ones(3), self._mass, measure * self.problem.mass_vector()]
        )
        if self.dimension == 2:
            self._colours = colour_cells(geometry.ni, geometry.nj)
            self._wall_colours = colour_cells(geometry.ni, geometry.nj, WALL_STENCIL)

    def fluid_order(self) -> np.ndarray:
        """The fill-reducing order of the fluid unknowns that the model's FOM was
        factorised in (:mod:`rompc_core.sparse_lu`): the residual's own ``fill_order``,
        the 2-D grid's or the 3-D cell graph's nested dissection (as ``offline.aero_model``)."""
        return self.problem.fill_order()

    def _derivatives(self, w: np.ndarray, xi: np.ndarray, rate: np.ndarray):
        p = self.problem
        if self.dimension == 3:
            return nondimensional_derivatives_3d(p, w, xi, rate)
        return nondimensional_derivatives(p, w, self._colours, xi, rate, self._wall_colours)

    @property
    def n(self) -> int:
        return N_RIGID + self.n_fluid

    def rigid_forces(
        self, cfd_loads: np.ndarray, xi: np.ndarray, xi_dot: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """Right-hand side of eq. (2) without the disturbance: ``[f_x, f_z, M]`` (N, N m)
        from the CFD loads (solver units per span), the attitude, the rates and the
        command deviation ``u = [dT_c, dM_c]``."""
        c = self.constants
        thrust = c.thrust0 + u[0]
        theta = xi[2]
        f = self._load_scale * cfd_loads + self._gravity
        f[:2] += parasite_drag(c.parasite_k, self._air, xi_dot[:2])
        f[0] -= thrust * np.cos(theta)
        f[1] += thrust * np.sin(theta)
        f[2] += c.moment0 + u[1] + thrust * c.dz_thrust
        return f

    @staticmethod
    def air_rates(xi_dot: np.ndarray, wind: np.ndarray | None) -> np.ndarray:
        """The rates the aerodynamics see: ``xi_dot - [g_x, g_z, 0]`` (:mod:`rompc_core.gust`:
        a uniform gust is a mesh velocity ``-g`` for the fluid and the parasite drag)."""
        if wind is None:
            return xi_dot
        out = np.array(xi_dot, dtype=float)
        out[:2] -= wind
        return out

    def rhs(
        self,
        x: np.ndarray,
        u: np.ndarray,
        d: np.ndarray | None = None,
        wind: np.ndarray | None = None,
    ) -> np.ndarray:
        """``g(x, u, d, wind)``: ``E x' = g`` (module docstring; ``wind`` m/s in R)."""
        xi, xi_dot = x[:3], x[3:6]
        p = self.problem
        w = p.to_field(self.w0 + x[N_RIGID:])
        air = self.air_rates(xi_dot, wind)
        res, loads = p.residual_and_loads(w, self._s_xi * xi, self._s_rate * air)
        f = self.rigid_forces(loads, xi, air, u)
        if d is not None:
            f = f + d
        return np.concatenate([xi_dot, f, -self._fluid_scale * p.to_vector(res)])

    def jacobian(
        self, x: np.ndarray, u: np.ndarray, wind: np.ndarray | None = None
    ) -> sp.csr_matrix:
        """``dg/dx`` at ``(x, u)``, exact (:mod:`rompc_core.euler.derivatives`), in the block
        layout of the linear FOM (:mod:`offline.fom`), which it equals at trim (tested)::

            [[0,                  I,                       0              ],
             [Ls dL/dxi S_xi + T, Ls dL/dxi_dot S_rate + P, Ls dL/dw       ],
             [-s dF/dxi S_xi,     -s dF/dxi_dot S_rate,     -s dF/dw       ]]

        with ``Ls`` the load scale, ``s = L^2 / t_s``, ``T`` the thrust's rotation
        ``(T sin theta, T cos theta, 0)`` in the theta column and ``P`` the parasite
        drag's rate derivative (taken at the air-relative rates with ``wind``)."""
        c = self.constants
        p = self.problem
        xi, xi_dot = x[:3], self.air_rates(x[3:6], wind)
        w = p.to_field(self.w0 + x[N_RIGID:])
        d = self._derivatives(w, self._s_xi * xi, self._s_rate * xi_dot)
        ls = self._load_scale[:, None]
        f_xi = ls * d.dL_dxi * self._s_xi
        thrust = c.thrust0 + u[0]
        f_xi[0, 2] += thrust * np.sin(xi[2])
        f_xi[1, 2] += thrust * np.cos(xi[2])
        f_rate = ls * d.dL_dxidot * self._s_rate
        f_rate[:2, :2] += parasite_drag_derivative(c.parasite_k, self._air, xi_dot[:2])
        s = self._fluid_scale
        n = self.n_fluid
        return sp.bmat(
            [
                [None, sp.eye(3), sp.csr_matrix((3, n))],
                [sp.csr_matrix(f_xi), sp.csr_matrix(f_rate), sp.diags(ls[:, 0]) @ d.dL_dw],
                [
                    sp.csr_matrix(-s * d.dF_dxi * self._s_xi),
                    sp.csr_matrix(-s * d.dF_dxidot * self._s_rate),
                    -s * d.dF_dw,
                ],
            ],
            format="csr",
        )
