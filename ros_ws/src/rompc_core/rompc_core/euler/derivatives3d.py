"""Exact derivatives of the 3-D wing's residual and wall loads (paper eqs. 3-4), solver units.

The same quantities as the 2-D section's :func:`rompc_core.euler.derivatives.
nondimensional_derivatives`, in the same :class:`NondimensionalDerivatives`: coloured
complex steps on the cell pattern of :class:`rompc_core.euler.residual3d.EulerResidual3D`
for the fluid columns (:func:`rompc_core.euler.jacobian.pattern_jacobian`), one complex
step per rigid-body coordinate for the others.  The loads are the whole aircraft's (both
halves).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rompc_core.euler.derivatives import NondimensionalDerivatives
from rompc_core.euler.jacobian import colour_pattern, complex_step_columns, pattern_jacobian
from rompc_core.euler.residual3d import EulerResidual3D


def wall_load_pattern(problem: EulerResidual3D) -> sp.csr_matrix:
    """Wall face ``(i, k)`` (flat ``i * kt + k``) depends on the cells ``(i, 0..1, k)``."""
    ni, nj, nk, kt = problem.ni, problem.nj, problem.nk, problem.k_tip
    ii, kk = np.meshgrid(np.arange(ni), np.arange(kt), indexing="ij")
    rows = np.tile((ii * kt + kk).ravel(), 2)
    cols = np.concatenate([((ii * nj + j) * nk + kk).ravel() for j in (0, 1)])
    shape = (ni * kt, ni * nj * nk)
    return sp.csr_matrix((np.ones(rows.size, dtype=bool), (rows, cols)), shape=shape)


def nondimensional_derivatives_3d(
    problem: EulerResidual3D,
    w: np.ndarray,
    xi: np.ndarray | None = None,
    xi_dot: np.ndarray | None = None,
) -> NondimensionalDerivatives:
    """All partial derivatives of ``F`` and of the total loads at ``(w, xi, xi_dot)``."""
    xi = np.zeros(3) if xi is None else np.asarray(xi, dtype=float)
    xi_dot = np.zeros(3) if xi_dot is None else np.asarray(xi_dot, dtype=float)
    dF_dw = problem.state_jacobian(w, xi, xi_dot)
    dF_dxi = complex_step_columns(lambda x: problem.to_vector(problem.residual(w, x, xi_dot)), xi)
    dF_dxidot = complex_step_columns(
        lambda x: problem.to_vector(problem.residual(w, xi, x)), xi_dot
    )
    pattern = wall_load_pattern(problem)
    face = pattern_jacobian(
        lambda wc: problem.wall_face_loads(wc, xi, xi_dot), w, pattern, colour_pattern(pattern)
    )
    # rows of `face` are 3 * f + k (k = f_x, f_z, M); both halves: twice the sum
    summer = sp.kron(2.0 * np.ones((1, pattern.shape[0])), sp.eye(3), format="csr")
    dL_dw = (summer @ face).tocsr()
    dL_dxi = complex_step_columns(lambda x: problem.loads(w, x, xi_dot), xi)
    dL_dxidot = complex_step_columns(lambda x: problem.loads(w, xi, x), xi_dot)
    return NondimensionalDerivatives(dF_dw, dF_dxi, dF_dxidot, dL_dw, dL_dxi, dL_dxidot)
