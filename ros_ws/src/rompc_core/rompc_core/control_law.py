"""The UAV control law of paper eq. (16): ``u = u_bar + K (x_hat - x_bar)``.

``u_bar`` is the first input of the current ROMPC plan (held between solves),
``x_hat`` the estimate of eq. (15) and ``x_bar`` the nominal ROM state of eq. (12),
both at the current substep.  ``K`` is the LQR gain of paper V.B with the sign
convention of :mod:`offline.synthesis.gains` (``A^r + B^r K`` Hurwitz).
"""

from __future__ import annotations

import math

import numpy as np

from rompc_core.estimator import check_matrix, check_vector, is_plain


class ControlLaw:
    """Eq. (16)."""

    def __init__(self, k) -> None:
        self.k = check_matrix("control_law.k", k, (None, None))
        self.m, self.n = self.k.shape
        self._sx, self._su = (self.n,), (self.m,)

    def _checked(self, xhat, xbar) -> tuple[np.ndarray, np.ndarray]:
        return (
            check_vector("control_law.xhat", xhat, self.n),
            check_vector("control_law.xbar", xbar, self.n),
        )

    def feedback(self, xhat: np.ndarray, xbar: np.ndarray) -> np.ndarray:
        """The ancillary term ``K (x_hat - x_bar)``."""
        if not (is_plain(xhat, self._sx) and is_plain(xbar, self._sx)):
            xhat, xbar = self._checked(xhat, xbar)
        e = xhat - xbar
        if not math.isfinite(e.dot(e)):
            self._checked(xhat, xbar)  # raises naming a non-finite field (else: overflow only)
        return self.k.dot(e)

    def compute(self, ubar: np.ndarray, xhat: np.ndarray, xbar: np.ndarray) -> np.ndarray:
        """The command ``u = u_bar + K (x_hat - x_bar)`` applied to the UAV."""
        if not is_plain(ubar, self._su) or not math.isfinite(ubar.dot(ubar)):
            ubar = check_vector("control_law.ubar", ubar, self.m)
        return ubar + self.feedback(xhat, xbar)
