"""The nominal ROM of paper eq. (12), propagated at the control substep.

``x_bar' = A^r x_bar + B^r u_bar`` with ``u_bar`` held (zero-order hold).  Exact ZOH
at ``dt``::

    x_bar+ = Phi_h x_bar + Gamma_h u_bar,   Phi_h = exp(A^r dt),
    Gamma_h = int_0^dt exp(A^r s) ds B^r.

Because the exponential is a semigroup, five such steps at dt = 0.01 s with the
same ``u_bar`` give exactly the 0.05 s model of eq. (13) that the MPC plans with
(``Phi_h^5 = A``, ``sum_i Phi_h^i Gamma_h = B``), so between QP solves ``x_bar``
is the continuous-time ROM trajectory of paper IV.D sampled every substep.
"""

from __future__ import annotations

import math

import numpy as np

from rompc_core.estimator import check_dt, check_matrix, check_vector, is_plain
from rompc_core.systems import zoh


class NominalROM:
    """Eq. (12) under ZOH at ``dt``: ``x_bar+ = Phi_h x_bar + Gamma_h u_bar``."""

    def __init__(self, ar, br, dt: float = 0.01) -> None:
        ar = check_matrix("nominal.ar", ar, (None, None))
        n = ar.shape[0]
        ar = check_matrix("nominal.ar", ar, (n, n))
        br = check_matrix("nominal.br", br, (n, None))
        self.dt = check_dt("nominal.dt", dt)
        self.n, self.m = n, br.shape[1]
        self.phi, self.gamma = zoh(ar, br, self.dt)
        # [Phi_h, Gamma_h]: one matrix-vector product a step
        self._stacked = np.ascontiguousarray(np.hstack([self.phi, self.gamma]))
        self._sx, self._su = (self.n,), (self.m,)

    def intersample_maps(self, substeps: int) -> tuple[np.ndarray, np.ndarray]:
        """``(A_s, B_s)`` for ``s = 1 .. substeps - 1`` (stacked): ``s`` steps of
        :meth:`step` from ``x`` under a held ``u`` give ``A_s x + B_s u``, where the MPC
        step is ``substeps`` of these (the QP's rows between samples,
        :mod:`rompc_core.mpc`)."""
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
            raise ValueError(f"nominal.substeps must be a positive integer, got {substeps!r}")
        a_s, b_s = np.eye(self.n), np.zeros((self.n, self.m))
        out_a, out_b = [], []
        for _ in range(int(substeps) - 1):
            a_s, b_s = self.phi @ a_s, self.phi @ b_s + self.gamma
            out_a.append(a_s)
            out_b.append(b_s)
        shape = (len(out_a), self.n)
        return (
            np.array(out_a).reshape(*shape, self.n),
            np.array(out_b).reshape(*shape, self.m),
        )

    def step(self, xbar: np.ndarray, ubar: np.ndarray) -> np.ndarray:
        """The nominal state one step later with ``ubar`` held."""
        if not (is_plain(xbar, self._sx) and is_plain(ubar, self._su)):
            xbar = check_vector("nominal.xbar", xbar, self.n)
            ubar = check_vector("nominal.ubar", ubar, self.m)
        z = np.concatenate((xbar, ubar))
        if not math.isfinite(z.dot(z)):
            check_vector("nominal.xbar", xbar, self.n)  # raises naming a non-finite field
            check_vector("nominal.ubar", ubar, self.m)
        return self._stacked.dot(z)
