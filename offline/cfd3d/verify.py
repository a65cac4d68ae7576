"""Linear aerodynamic characteristics of the 3-D wing from its exact linearisation (issue 14).

At a converged state ``w`` the steady response to a change of the free stream's angle
``alpha`` with the body fixed is ``dw = -J^{-1} dF/d alpha`` (one complex step in the
far-field state gives ``dF/d alpha``).  The body fixed, the moment arms do not turn,
so the aerodynamic centre below does not depend on the moment reference.  From it:

* ``C_L,alpha = dL / (q S)`` per rad, ``q = M^2 / 2`` in solver units, ``S`` the
  planform area (both halves) in ``MAC^2``;
* the aerodynamic centre ``x_ac = x_cg - (dM/dN) c_bar`` (x aft, M nose-up about the
  c.g., ``N`` the force normal to the root chord), also as a fraction of the meshed
  planform's MAC behind its leading edge, the convention of
  :class:`offline.theory.vortex_lattice.VLMResult` (and of the panel method);
* the span loading ``c c_l / (C_L c_avg)`` of the lift *change* at the spanwise layers'
  mid-planes (``c_avg = S / b``, so that its mean over the span is 1), from the wall
  faces' loads differentiated along ``dw`` by one complex step;
* the span efficiency ``e`` and the induced drag factor ``K = 1 / (pi A e)`` of
  ``C_Di = K C_L^2`` from that loading's Trefftz-plane drag
  (:func:`offline.theory.vortex_lattice.strip_span_efficiency`, the layers as strips).
  Not from the surface pressures: on these meshes their drag is mostly the spurious
  entropy of the discretisation (``C_D`` 0.021 at ``alpha = 0`` on level 1 against an
  induced ``C_Di`` of about 0.001 at trim; docs/cfd.md section 20.4).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from offline.theory.vortex_lattice import Planform, strip_span_efficiency
from rompc_core.euler.derivatives import NondimensionalDerivatives
from rompc_core.euler.jacobian import STEP
from rompc_core.euler.residual import FlowCondition
from rompc_core.euler.residual3d import EulerResidual3D
from rompc_core.sparse_lu import OrderedLU


@dataclass(frozen=True)
class WingCharacteristics:
    """Linear characteristics of the Euler wing (module doc); lengths in metres."""

    cl_alpha: float
    x_ac: float
    x_ac_mac: float
    static_margin: float  # (x_ac - x_cg) / the vehicle's MAC: positive is stable
    eta: np.ndarray  # 2 y / b at the layers' mid-planes
    span_loading: np.ndarray
    span_efficiency: float  # e of C_Di = C_L^2 / (pi A e), Trefftz plane of the loading
    induced_drag_factor: float  # K = 1 / (pi A e), A the planform's aspect ratio


def _flow_angle_partials(problem: EulerResidual3D, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``dF/d alpha`` (vector) and ``d loads / d alpha`` at fixed ``w``: one complex step in
    the free stream's direction (the far-field ghosts), the body and its mesh fixed."""
    flow = FlowCondition(problem.flow.mach, problem.flow.alpha + 1j * STEP)
    stepped = dataclasses.replace(problem, flow=flow)
    res = np.imag(problem.to_vector(stepped.residual(w.astype(complex)))) / STEP
    loads = np.imag(stepped.loads(w.astype(complex))) / STEP
    return res, loads


def wing_characteristics(
    problem: EulerResidual3D,
    w: np.ndarray,
    d: NondimensionalDerivatives,
    planform: Planform,
    lu: OrderedLU | None = None,
) -> WingCharacteristics:
    """:class:`WingCharacteristics` at ``w`` of the wing meshed on ``planform`` (its area is
    the reference; ``x_ac_mac`` is referred to its own MAC, as the vortex lattice's)."""
    if lu is None:
        lu = OrderedLU(d.dF_dw, problem.fill_order())
    dres, dloads_direct = _flow_angle_partials(problem, w)
    dw = -lu.solve(dres)
    dload = d.dL_dw @ dw + dloads_direct
    loads = problem.loads(w)
    mac = problem.length
    alpha = problem.flow.alpha
    # lift is normal to the free stream, which turns with alpha
    dlift = (
        dload[1] * np.cos(alpha)
        - dload[0] * np.sin(alpha)
        - loads[1] * np.sin(alpha)
        - loads[0] * np.cos(alpha)
    )
    area = planform.area / mac**2
    q = 0.5 * problem.flow.mach**2
    x_cg = problem.centre[0]
    x_ac = x_cg - dload[2] / dload[1] * mac  # N = f_z: the body stays fixed
    faces = problem.wall_face_loads(w + 1j * STEP * problem.to_field(dw))
    base, dfaces = np.real(faces), np.imag(faces) / STEP
    lift_faces = (
        dfaces[1] * np.cos(alpha)
        - dfaces[0] * np.sin(alpha)
        - base[1] * np.sin(alpha)
        - base[0] * np.cos(alpha)
    )
    y = problem.mesh.y_stations[: problem.k_tip + 1] / mac
    per_span = lift_faces.sum(axis=0) / np.diff(y)
    b = 2.0 * planform.semispan / mac
    e = strip_span_efficiency(y, lift_faces.sum(axis=0))
    return WingCharacteristics(
        cl_alpha=float(dlift / (q * area)),
        x_ac=float(x_ac),
        x_ac_mac=float((x_ac - planform.x_le_mac) / planform.mac),
        static_margin=float((x_ac - x_cg) / mac),
        eta=0.5 * (y[:-1] + y[1:]) / (0.5 * b),
        span_loading=per_span * b / dlift,
        span_efficiency=e,
        induced_drag_factor=float(1.0 / (np.pi * planform.aspect_ratio * e)),
    )
