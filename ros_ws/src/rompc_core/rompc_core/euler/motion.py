"""Rigid motion of the body-fitted mesh by the rigid-body state (paper III.A).

``xi = [p_x, p_z, theta]`` are the displacement of the body reference point (the
centre of mass) in the relative frame R (x aft, z up) and the nose-up pitch
rotation about it.  A point ``r`` of the reference mesh moves to
``x_cg + p + Rot(theta) (r - x_cg)`` with::

    Rot(theta) = [[cos theta,  sin theta],
                  [-sin theta, cos theta]]

(nose-up: the nose, at -x, rises).  Its velocity is
``p_dot + theta_dot * [r'_z, -r'_x]`` with ``r' = Rot(theta)(r - x_cg)``.  Rigid motion
leaves cell areas unchanged, so ``A(xi) = A0`` and the ``E(w) xi_dot`` term of eq. (1)
vanishes; the face velocities are exact at face mid-points (the velocity field is
linear), which is what makes the scheme free-stream preserving (discrete geometric
conservation law).
"""

from __future__ import annotations

import numpy as np


def rotate(theta: complex, vec: np.ndarray) -> np.ndarray:
    """Apply ``Rot(theta)`` to a (2, ...) array of vectors."""
    c = np.cos(theta)
    s = np.sin(theta)
    return np.stack([c * vec[0] + s * vec[1], -s * vec[0] + c * vec[1]])


def moved_points(
    points: np.ndarray, xi: np.ndarray, centre: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions of reference ``points`` (2, ...) after the motion ``xi``.

    Returns ``(position, arm)`` where ``arm = Rot(theta)(r - x_cg)`` is the rotated
    lever arm about the moved centre of mass.
    """
    shape = (2,) + (1,) * (points.ndim - 1)
    rel = points - centre.reshape(shape)
    arm = rotate(xi[2], rel)
    pos = arm + (centre + xi[:2]).reshape(shape)
    return pos, arm


def point_velocity(arm: np.ndarray, xi_dot: np.ndarray) -> np.ndarray:
    """Velocity (2, ...) of material points with lever arm ``arm`` under the rates ``xi_dot``."""
    shape = (2,) + (1,) * (arm.ndim - 1)
    return xi_dot[:2].reshape(shape) + xi_dot[2] * np.stack([arm[1], -arm[0]])
