"""Discretisation and the gains K, L of the ROMPC scheme (paper IV.B-D, V.B).

* ``zoh``: zero-order-hold discretisation of the ROM at dt (eq. 13), exact through
  the exponential of the augmented matrix ``[[A, B], [0, 0]] dt``.
* ``K``: infinite-horizon continuous LQR on the ROM with ``Q = V^T Q^f V`` and
  ``R = R^f`` (paper V.B); the control law is ``u = u_bar + K (x_hat - x_bar)``
  (eq. 16), so ``A^r + B^r K`` is Hurwitz.
* ``L``: the dual LQR (a steady Kalman filter) for ``A^r - L C^r`` with process
  weight ``Bd^r diag(d_max^2) Bd^r^T + eps I`` and measurement weight ``diag(v_max^2)``:
  the disturbance and noise boxes of paper V play the role of one-sigma levels.
  The paper leaves L's weights unstated; these make L as aggressive as the
  measurements' quality allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from offline.rom import ReducedOrderModel
from rompc_core.systems import zoh
from rompc_core.vehicle import N_RIGID

# paper V: Q^f = diag(10, 10, 1000, 100, 100, 100, 0.001 ...), R^f = I
Q_RIGID = (10.0, 10.0, 1000.0, 100.0, 100.0, 100.0)
Q_FLUID = 1e-3


def state_weight(rom: ReducedOrderModel, q_rigid=Q_RIGID, q_fluid: float = Q_FLUID) -> np.ndarray:
    """``Q = V^T Q^f V`` for ``Q^f = diag(q_rigid, q_fluid I)`` (V with the static correction)."""
    fluid_rows = np.hstack([rom.T_cfd, rom.V_cfd])  # fluid rows of V
    q = q_fluid * (fluid_rows.T @ fluid_rows)
    q[:N_RIGID, :N_RIGID] += np.diag(q_rigid)
    return 0.5 * (q + q.T)


def lqr(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous LQR: ``(K, P)`` with ``K = -R^-1 B^T P`` (``A + B K`` Hurwitz)."""
    p = sla.solve_continuous_are(a, b, q, r)
    return -np.linalg.solve(r, b.T @ p), p


def dlqr(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR: ``(K, P)`` with ``K = -(R + B^T P B)^-1 B^T P A``."""
    p = sla.solve_discrete_are(a, b, q, r)
    return -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a), p


def estimator_gain(
    a: np.ndarray,
    c: np.ndarray,
    bd: np.ndarray,
    d_max: np.ndarray,
    v_max: np.ndarray,
    eps: float = 1e-6,
) -> np.ndarray:
    """``L`` with ``A - L C`` Hurwitz: the dual LQR with the weights of the module docstring."""
    qe = bd @ np.diag(np.asarray(d_max) ** 2) @ bd.T + eps * np.eye(a.shape[0])
    re = np.diag(np.asarray(v_max) ** 2)
    p = sla.solve_continuous_are(a.T, c.T, qe, re)
    return p @ c.T @ np.linalg.inv(re)


@dataclass
class Gains:
    K: np.ndarray
    L: np.ndarray
    P_lqr: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    dt: float


def design_gains(
    rom: ReducedOrderModel,
    d_max: np.ndarray,
    v_max: np.ndarray,
    dt: float = 0.05,
    r_input: np.ndarray | None = None,
    q_rigid=Q_RIGID,
    q_fluid: float = Q_FLUID,
) -> Gains:
    """K, L and the ZOH ROM of paper V.B."""
    q = state_weight(rom, q_rigid, q_fluid)
    r = np.eye(rom.Br.shape[1]) if r_input is None else r_input
    k, p = lqr(rom.Ar, rom.Br, q, r)
    lgain = estimator_gain(rom.Ar, rom.Cr, rom.Bdr, d_max, v_max)
    ad, bd = zoh(rom.Ar, rom.Br, dt)
    return Gains(K=k, L=lgain, P_lqr=p, Q=q, R=r, Ad=ad, Bd=bd, dt=dt)
