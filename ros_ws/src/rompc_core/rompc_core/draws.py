"""Disturbance and noise sequences from their boxes (paper V), held over each substep.

``d`` and ``v`` are drawn once per substep from ``|d| <= d_max``, ``|v| <= v_max``:
``"off"`` (zeros), ``"uniform"`` (uniform in the box) or ``"vertices"`` (each component
``+-bound`` with probability 1/2, for worst-case Monte Carlo), or given whole (a
worst-case sequence). The paper's boxes are the defaults.
"""

from __future__ import annotations

import numpy as np

from rompc_core.bounds import DisturbanceBounds, NoiseBounds

DISTURBANCE_BOX = DisturbanceBounds().box  # N, N, N m
NOISE_BOX = NoiseBounds().box  # m, m, rad, m/s, m/s, rad/s
DRAW_MODES = ("off", "uniform", "vertices")


def draw_box(rng: np.random.Generator, bound: np.ndarray, count: int, mode: str) -> np.ndarray:
    """``count`` draws from the box ``|w| <= bound`` (``mode`` in :data:`DRAW_MODES`)."""
    bound = np.asarray(bound, dtype=float)
    if mode == "off":
        return np.zeros((count, bound.size))
    if mode == "uniform":
        return rng.uniform(-1.0, 1.0, size=(count, bound.size)) * bound
    if mode == "vertices":
        return (2.0 * rng.integers(0, 2, size=(count, bound.size)) - 1.0) * bound
    raise ValueError(f"draw mode must be one of {DRAW_MODES}, got {mode!r}")


def box_sequence(
    name: str, spec: str | np.ndarray, rng: np.random.Generator, bound: np.ndarray, count: int
) -> np.ndarray:
    """``count`` values of ``name``: drawn (``spec`` a mode of :data:`DRAW_MODES`) or
    given (an array of shape ``(count, len(bound))`` inside the box)."""
    bound = np.asarray(bound, dtype=float)
    if isinstance(spec, str):
        if spec not in DRAW_MODES:
            raise ValueError(f"{name} must be one of {DRAW_MODES} or an array, got {spec!r}")
        return draw_box(rng, bound, count, spec)
    seq = np.asarray(spec, dtype=float)
    if seq.shape != (count, bound.size) or not np.all(np.isfinite(seq)):
        raise ValueError(
            f"{name} must be a finite array of shape {(count, bound.size)} "
            f"(one row per substep), got shape {seq.shape}"
        )
    if np.any(np.abs(seq) > bound * (1.0 + 1e-12)):
        raise ValueError(f"{name} leaves its box |{name}| <= {bound}")
    return seq
