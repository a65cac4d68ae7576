"""Inputs and outputs in their own units: balanced truncation of the scaled system.

Balanced truncation weighs every input and output in the units the model is written
in, so a model whose outputs span orders of magnitude (a temperature in K beside a
heat flow in W, or our loads in N beside rates in rad/s) spends its states on what is
numerically large.  Balancing ``S_y C``, ``B S_u`` instead, with ``S_u`` the size of
each input (its bound) and ``S_y`` the inverse size of each output (``1 / bound``),
makes the error bound ``2 sum hsv`` one of relative errors per channel.  The
projection is then applied to the unscaled model (scaling decides which subspace is
kept, not the ROM's units): :func:`unscale_reduced`.  The UAV's ROM stage does the same
with the rigid-body scales (:mod:`offline.synthesis.rom_stage`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rompc_core.systems import DescriptorSystem, SystemShapeError


def _scales(name: str, values, size: int) -> np.ndarray:
    s = np.asarray(values, dtype=float).ravel()
    if s.size != size or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise SystemShapeError(f"{name} must be {size} positive finite numbers, got {values!r}")
    return s


def scaled_system(sys: DescriptorSystem, input_scale, output_size) -> DescriptorSystem:
    """``(E, A, B S_u, S_y C, S_y D S_u)`` with ``S_u = diag(input_scale)``, ``S_y =
    diag(1 / output_size)``: every input and output of size 1."""
    s_u = _scales("input_scale", input_scale, sys.m)
    s_y = 1.0 / _scales("output_size", output_size, sys.p)
    return replace(
        sys,
        B=sys.B * s_u,
        C=s_y[:, None] * sys.C,
        D=s_y[:, None] * sys.D * s_u,
        Dw=None if sys.Dw is None else s_y[:, None] * sys.Dw,
    )


def unscale_reduced(reduced: DescriptorSystem, input_scale, output_size) -> DescriptorSystem:
    """The reduced model of :func:`scaled_system` back in the model's own units."""
    s_u = _scales("input_scale", input_scale, reduced.m)
    s_y = _scales("output_size", output_size, reduced.p)
    return replace(
        reduced,
        B=reduced.B / s_u,
        C=s_y[:, None] * reduced.C,
        D=s_y[:, None] * reduced.D / s_u,
        Dw=None if reduced.Dw is None else s_y[:, None] * reduced.Dw,
    )
