"""Linearisation about the glideslope trim: eqs. (3) and (4) of the paper.

Fluid (eq. 3), in seconds, multiplied through by ``L^2`` so that ``A0`` holds the
cell areas in m^2::

    A0 dw' + H0 dw + C0 dxi' + G0 dxi = 0
    A0 = L^2 diag(areas),  H0 = L^2 dF/dw / t_s,
    G0 = L^2 dF/dxi_nd S_xi / t_s,  C0 = L^2 dF/dxi_dot_nd S_rate / t_s

with ``t_s = L / c_inf``, ``S_xi = diag(1/L, 1/L, 1)`` and ``S_rate = diag(1/c, 1/c,
L/c)`` converting SI rigid-body coordinates to solver units.  ``dw`` stays in solver
units (rho_inf, rho_inf c_inf, rho_inf c_inf^2), interleaved per cell.

Rigid body (eq. 4, extended by a rate term)::

    M dxi'' = E0 dxi + E1 dxi' + P0 dw + B0 dtau + D0 d

``E0 = [[0,0,0],[0,0,T_c0],[0,0,0]] + d f_aero / d xi`` (the aero part of the theta
column is the frozen-fluid rotation of the wall loads, ``[f_z, -f_x, 0]``);
``E1 = d f_aero / d xi_dot`` is the parasite-drag damping plus the direct dependence
of the CFD wall loads on the wall velocity, which is exactly zero for our pressure
wall flux (the wall velocity only enters its energy component) but is kept so that
other wall treatments stay consistent.  The paper's model has no parasite drag and
so no E1; the FOM must carry ``M^-1 E1`` in its velocity block;
``P0 = d f_aero / dw``; ``B0 = [[-1, 0], [0, 0], [dz, 1]]``; ``D0 = I``.  All
derivatives are exact (complex step, :mod:`rompc_core.euler.jacobian`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from offline.cfd.trim import TrimResult, scales
from offline.uav import FlightCondition, UAVParams, parasite_drag_rate_derivative
from rompc_core.euler.derivatives import NondimensionalDerivatives, nondimensional_derivatives


@dataclass
class LinearAeroModel:
    """Sparse operators of eqs. (3)-(4) in SI (fluid state in solver units)."""

    A0: np.ndarray  # diagonal of A0 (m^2)
    H0: sp.csr_matrix
    C0: np.ndarray  # n_cfd x 3
    G0: np.ndarray  # n_cfd x 3
    P0: np.ndarray  # 3 x n_cfd
    E0: np.ndarray  # 3 x 3
    E1: np.ndarray  # 3 x 3
    B0: np.ndarray  # 3 x 2
    D0: np.ndarray  # 3 x 3
    M: np.ndarray  # 3 x 3
    w0: np.ndarray  # trim fluid state, interleaved, solver units
    meta: dict = field(default_factory=dict)

    @property
    def n_cfd(self) -> int:
        return int(self.A0.size)


def linearise(
    trim_result: TrimResult,
    uav: UAVParams,
    flight: FlightCondition,
    colours: np.ndarray | None = None,
) -> LinearAeroModel:
    """Assemble :class:`LinearAeroModel` of the 2-D section at the trim of ``trim_result``."""
    problem = trim_result.problem
    w0 = trim_result.steady.w
    sc = scales(uav, flight)
    d = nondimensional_derivatives(problem, w0, colours)
    load_scale = np.diag([sc.force_per_span, sc.force_per_span, sc.moment_per_span]) * uav.span
    meta = {
        "mesh_level": problem.mesh.spec.level,
        "n_cfd": problem.mesh.n_cfd,
        "farfield_chords": problem.mesh.spec.farfield_chords,
        "uav": uav.as_dict(),
        "ordering": "interleaved: 4 * (i * nj + j) + k, k = rho, rho u, rho v, rho E",
    }
    return assemble_linear_model(
        problem,
        d,
        trim_result,
        flight,
        length=sc.chord,
        dimension=2,
        load_scale=load_scale,
        mass_matrix=uav.mass_matrix,
        dz_thrust=uav.dz_thrust,
        parasite_rate=parasite_drag_rate_derivative(uav, flight, trim_result.alpha0),
        meta=meta,
    )


def assemble_linear_model(
    problem,
    d: NondimensionalDerivatives,
    trim_result: TrimResult,
    flight: FlightCondition,
    *,
    length: float,
    dimension: int,
    load_scale: np.ndarray,
    mass_matrix: np.ndarray,
    dz_thrust: float,
    parasite_rate: np.ndarray,
    meta: dict,
) -> LinearAeroModel:
    """The SI operators of eqs. (3)-(4) (module doc) from the solver-unit derivatives ``d``
    of a 2-D (``dimension`` 2: per unit span, times ``load_scale``'s span) or 3-D model.

    ``length``: the solver's unit of length (m); the fluid equations are multiplied
    through by ``length**dimension`` so that ``A0`` holds the cell areas (m^2) or
    volumes (m^3); ``load_scale`` turns solver loads into the aircraft's N and N m.
    """
    L, c = length, flight.sound_speed
    ts = L / c
    measure = L**dimension
    s_xi = np.diag([1.0 / L, 1.0 / L, 1.0])
    s_rate = np.diag([1.0 / c, 1.0 / c, L / c])
    a0 = measure * problem.mass_vector()
    h0 = (d.dF_dw * (measure / ts)).tocsr()
    g0 = (measure / ts) * d.dF_dxi @ s_xi
    c0 = (measure / ts) * d.dF_dxidot @ s_rate
    p0 = load_scale @ d.dL_dw.toarray()
    e0 = load_scale @ d.dL_dxi @ s_xi
    e0[1, 2] += trim_result.thrust0
    e1 = load_scale @ d.dL_dxidot @ s_rate
    e1[:2, :2] += parasite_rate
    b0 = np.array([[-1.0, 0.0], [0.0, 0.0], [dz_thrust, 1.0]])
    full_meta = {
        "mach": flight.mach,
        "alpha0_rad": trim_result.alpha0,
        "theta0_rad": trim_result.theta0,
        "thrust0_N": trim_result.thrust0,
        "moment0_Nm": trim_result.moment0,
        "flux": {
            "scheme": "roe-ale",
            "low_mach_fix": problem.options.low_mach_fix,
            "mach_floor": problem.options.mach_floor,
            "abs_smoothing": problem.options.abs_smoothing,
        },
        "flight": flight.as_dict(),
        "scales": {
            "rho": flight.density,
            "sound_speed": c,
            "chord": L,
            "time": ts,
        },
        "state_units": "solver units: rho_inf, rho_inf c_inf, rho_inf c_inf^2",
        **meta,
    }
    return LinearAeroModel(
        A0=a0,
        H0=h0,
        C0=c0,
        G0=g0,
        P0=p0,
        E0=e0,
        E1=e1,
        B0=b0,
        D0=np.eye(3),
        M=mass_matrix,
        w0=problem.to_vector(trim_result.steady.w),
        meta=full_meta,
    )
