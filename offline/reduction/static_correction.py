"""Static correction of a projection-based ROM: exact steady-state gain.

Balanced truncation bounds the H-infinity error uniformly over frequency, but on the
CFD fluid subsystem the largest Hankel singular values belong to the fast,
acoustic-like response to the mesh velocities (piston-theory forces of order
``rho c S``), so a ROM with a 0.1 % tail can still miss the small, slow
pitching-moment derivatives that decide the static stability of the coupled
vehicle (measured on our model: the coupled BT ROM was statically unstable at
every order from 8 to 37 while the FOM is stable).  The classical remedy of
structural dynamics, the *static correction* (mode-acceleration method), keeps the
reduced dynamics and adds the quasi-static response of the truncated part: for
``E x' = A x + B u`` with ``W^T E V = I`` and ``A_r = W^T A V``, ``B_r = W^T B``::

    x  ~  V x_r + T u,      T = -A^{-1} B + V A_r^{-1} B_r  (n x m)

so that the lifted steady state ``V x_r + T u = -A^{-1} B u`` is the FOM's steady
state exactly (and ``C T`` is the DC-gain correction ``G(0) - G_r(0)``).  Two
properties make it fit the ROMPC framework unchanged:

* ``W^T A T = -W^T B + A_r A_r^{-1} B_r = 0``: the Petrov-Galerkin projection of
  the lifted model *is* the ROM ``(A_r, B_r)``; only the lift changes;
* the H-infinity error of ``G_r(s) + C T`` is at most ``2 ||G - G_r||_inf``
  (``|C T| = |G(0) - G_r(0)| <= ||G - G_r||_inf``), i.e. at most twice the
  balanced-truncation bound ``2 sum(neglected hsv)``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rompc_core.systems import DescriptorSystem


def static_correction(
    sys: DescriptorSystem,
    v: np.ndarray,
    w: np.ndarray,
    solve=None,
) -> np.ndarray:
    """``T = -A^{-1} B + V A_r^{-1} B_r`` for the ROM ``A_r = W^T A V``, ``B_r = W^T B``.

    ``w`` is normalised so that ``W^T E V = I`` (as :func:`balanced_truncation`
    returns it).  ``solve(rhs)`` solves with ``A`` (default: SuperLU of ``A``).
    """
    if v.shape != w.shape or v.shape[0] != sys.n:
        raise ValueError(f"V and W must both be {sys.n} x r, got {v.shape} and {w.shape}")
    if solve is None:
        solve = spla.splu(sp.csc_matrix(sys.A)).solve
    ar = w.T @ (sys.A @ v)
    br = w.T @ sys.B
    return -solve(sys.B) + v @ np.linalg.solve(ar, br)
