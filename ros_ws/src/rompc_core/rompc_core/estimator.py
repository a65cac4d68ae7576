"""The reduced order state estimator of paper eq. (15), discretised exactly.

Continuous time (eq. 15)::

    x_hat' = A^r x_hat + B^r u + L (y^f - C^r x_hat)
           = (A^r - L C^r) x_hat + B^r u + L y^f

With ``u`` and ``y^f`` both held constant over one step ``dt`` (the 0.01 s substep
of paper V.C, where the measurement and the command are sampled), the exact
zero-order-hold solution is::

    x_hat+ = Phi_e x_hat + Gamma_u u + Gamma_y y,
    [Phi_e, Gamma_u, Gamma_y] = first n rows of expm([[A^r - L C^r, B^r, L], [0, 0, 0]] dt)

(the same augmented exponential as :func:`rompc_core.systems.zoh`).

This module also holds the small validation helpers the other run-time core
classes share (:func:`check_matrix`, :func:`check_vector`): every error names the
offending field and the expected shape.
"""

from __future__ import annotations

import math

import numpy as np

from rompc_core.systems import zoh


def check_matrix(name: str, a, shape: tuple[int | None, int | None]) -> np.ndarray:
    """``a`` as a finite float matrix of ``shape`` (``None``: any size); else ValueError."""
    out = np.asarray(a, dtype=float)
    if out.ndim != 2:
        raise ValueError(f"{name} must be a matrix, got an array of shape {out.shape}")
    for got, want in zip(out.shape, shape, strict=True):
        if want is not None and got != want:
            want_txt = " x ".join("any" if s is None else str(s) for s in shape)
            raise ValueError(f"{name} must be {want_txt}, got {out.shape[0]} x {out.shape[1]}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} has non-finite entries")
    return out


def check_vector(name: str, x, n: int) -> np.ndarray:
    """``x`` as a finite float vector of length ``n``; else ValueError naming ``name``."""
    out = np.asarray(x, dtype=float)
    if out.shape != (n,):
        raise ValueError(f"{name} must be a vector of length {n}, got shape {out.shape}")
    # the sum is finite iff every entry is (up to overflow near 1e308): a few times
    # cheaper than np.isfinite on small vectors, which matters at 100 Hz
    if not math.isfinite(out.sum()):
        raise ValueError(f"{name} has non-finite entries: {out}")
    return out


_F64 = np.dtype(np.float64)


def is_plain(x, shape: tuple[int]) -> bool:
    """``x`` is already a float64 ndarray of ``shape`` (finiteness not checked here).

    The run-time ``step`` methods take a fast path for such inputs (no conversion),
    check finiteness once on the stacked input (``z.dot(z)`` is finite iff every
    entry is, short of overflow), and hand anything else to :func:`check_vector`,
    which converts lists and integer arrays and raises naming the field.
    """
    return type(x) is np.ndarray and x.shape == shape and (x.dtype is _F64 or x.dtype == _F64)


def check_dt(name: str, dt: float) -> float:
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"{name} must be a positive number of seconds, got {dt}")
    return float(dt)


class ReducedOrderEstimator:
    """Eq. (15) at a fixed step ``dt``: ``x_hat+ = Phi_e x_hat + Gamma_u u + Gamma_y y``."""

    def __init__(self, ar, br, cr, lgain, dt: float = 0.01, dr=None) -> None:
        """``dr``: the feed-through ``D`` of a plant that has one; a measurement ``y_k``
        then holds ``D u_{k-1}`` (:class:`rompc_core.plant.BackwardEulerPlant`), which
        :meth:`corrected` removes before the update."""
        ar = check_matrix("estimator.ar", ar, (None, None))
        n = ar.shape[0]
        ar = check_matrix("estimator.ar", ar, (n, n))
        br = check_matrix("estimator.br", br, (n, None))
        cr = check_matrix("estimator.cr", cr, (None, n))
        p = cr.shape[0]
        lgain = check_matrix("estimator.lgain", lgain, (n, p))
        self.dt = check_dt("estimator.dt", dt)
        self.n, self.m, self.p = n, br.shape[1], p
        self.cr = cr  # C^r: the prediction C^r x_hat that replaces a lost measurement
        self.dr = None
        if dr is not None and np.any(dr):
            self.dr = check_matrix("estimator.dr", dr, (p, br.shape[1]))
        phi, gam = zoh(ar - lgain @ cr, np.hstack([br, lgain]), self.dt)
        self.phi = phi
        self.gamma_u = np.ascontiguousarray(gam[:, : self.m])
        self.gamma_y = np.ascontiguousarray(gam[:, self.m :])
        # [Phi_e, Gamma_u, Gamma_y]: one matrix-vector product a step
        self._stacked = np.ascontiguousarray(np.hstack([phi, gam]))
        self._sx, self._su, self._sy = (self.n,), (self.m,), (self.p,)

    def _checked(self, xhat, u, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            check_vector("estimator.xhat", xhat, self.n),
            check_vector("estimator.u", u, self.m),
            check_vector("estimator.y", y, self.p),
        )

    def corrected(self, y: np.ndarray, u_previous: np.ndarray) -> np.ndarray:
        """``y_k - D u_{k-1}``: the measurement without the known feed-through."""
        return y if self.dr is None else y - self.dr @ u_previous

    def step(self, xhat: np.ndarray, u: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The estimate one step later, with the applied ``u`` and measured ``y`` held."""
        if not (is_plain(xhat, self._sx) and is_plain(u, self._su) and is_plain(y, self._sy)):
            xhat, u, y = self._checked(xhat, u, y)
        z = np.concatenate((xhat, u, y))
        if not math.isfinite(z.dot(z)):
            self._checked(xhat, u, y)  # raises naming a non-finite field (else: overflow only)
        return self._stacked.dot(z)
