"""Exact derivatives of the residual and of the wall loads at any state, solver units.

The linearisation of eqs. (3)-(4) (:mod:`offline.cfd.linearise`, at trim) and the
nonlinear plant's Jacobian refresh (:meth:`rompc_core.nonlinear_aircraft.NonlinearAircraft.
jacobian`, anywhere) both take them from :func:`nondimensional_derivatives`: coloured
complex steps (:mod:`rompc_core.euler.jacobian`) for the fluid columns, one complex
step per rigid-body coordinate for the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from rompc_core.euler.jacobian import colour_cells, complex_step_columns, structured_jacobian
from rompc_core.euler.residual import EulerResidual

#: the wall loads of face i depend on the cells (i, 0) and (i, 1)
WALL_STENCIL = ((0, 0), (0, 1))


@dataclass
class NondimensionalDerivatives:
    """Exact derivatives of the residual and the wall loads in solver units."""

    dF_dw: sp.csr_matrix
    dF_dxi: np.ndarray
    dF_dxidot: np.ndarray
    dL_dw: sp.csr_matrix
    dL_dxi: np.ndarray
    dL_dxidot: np.ndarray


def nondimensional_derivatives(
    problem: EulerResidual,
    w: np.ndarray,
    colours: np.ndarray | None = None,
    xi: np.ndarray | None = None,
    xi_dot: np.ndarray | None = None,
    wall_colours: np.ndarray | None = None,
) -> NondimensionalDerivatives:
    """All partial derivatives of ``F`` and of the total loads at ``(w, xi, xi_dot)``
    (``w`` a (4, ni, nj) field, ``xi``, ``xi_dot`` in solver units, zero if None)."""
    m = problem.mesh
    colours = colour_cells(m.ni, m.nj) if colours is None else colours
    xi = np.zeros(3) if xi is None else np.asarray(xi, dtype=float)
    xi_dot = np.zeros(3) if xi_dot is None else np.asarray(xi_dot, dtype=float)
    dF_dw = structured_jacobian(lambda wc: problem.residual(wc, xi, xi_dot), w, colours)
    dF_dxi = complex_step_columns(lambda x: problem.to_vector(problem.residual(w, x, xi_dot)), xi)
    dF_dxidot = complex_step_columns(
        lambda x: problem.to_vector(problem.residual(w, xi, x)), xi_dot
    )
    wall_colours = colour_cells(m.ni, m.nj, WALL_STENCIL) if wall_colours is None else wall_colours
    face = structured_jacobian(
        lambda wc: problem.wall_face_loads(wc, xi, xi_dot), w, wall_colours, stencil=WALL_STENCIL
    )
    # rows of `face` are 3 * i + k (k = fx, fz, M): sum over the wall faces
    summer = sp.kron(np.ones((1, m.ni)), sp.eye(3), format="csr")
    dL_dw = (summer @ face).tocsr()
    dL_dxi = complex_step_columns(lambda x: problem.loads(w, x, xi_dot), xi)
    dL_dxidot = complex_step_columns(lambda x: problem.loads(w, xi, x), xi_dot)
    return NondimensionalDerivatives(dF_dw, dF_dxi, dF_dxidot, dL_dw, dL_dxi, dL_dxidot)
