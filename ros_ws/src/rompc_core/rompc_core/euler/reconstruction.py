"""Second-order MUSCL reconstruction of face states (kappa scheme, unlimited).

For a face between cells ``c`` and ``c + 1`` along one index direction::

    q_L = q_c     + [(1 - k)(q_c - q_{c-1})     + (1 + k)(q_{c+1} - q_c)] / 4
    q_R = q_{c+1} - [(1 - k)(q_{c+2} - q_{c+1}) + (1 + k)(q_{c+1} - q_c)] / 4

with ``k = 1/3`` (third-order upwind-biased on uniform 1-D meshes).  The flow here is
smooth and subsonic, so no limiter is needed and the residual stays differentiable
(a limiter would make the linearisation of eq. (3) ill-defined).  Reconstruction is
done on primitive variables in index space.
"""

from __future__ import annotations

import numpy as np

KAPPA = 1.0 / 3.0


def muscl_pair(
    qm1: np.ndarray, q0: np.ndarray, q1: np.ndarray, q2: np.ndarray, kappa: float = KAPPA
) -> tuple[np.ndarray, np.ndarray]:
    """Left and right states at the face between ``q0`` and ``q1``."""
    d0 = q1 - q0
    ql = q0 + 0.25 * ((1.0 - kappa) * (q0 - qm1) + (1.0 + kappa) * d0)
    qr = q1 - 0.25 * ((1.0 - kappa) * (q2 - q1) + (1.0 + kappa) * d0)
    return ql, qr
