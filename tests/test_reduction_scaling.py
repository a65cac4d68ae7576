"""Balanced truncation of a model whose outputs span nine orders of magnitude: the
scaled reduction (offline.reduction.scaling) is accurate in every channel."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from offline.model_import import split_algebraic
from offline.model_import.examples import heat_plate
from offline.reduction import (
    balanced_truncation,
    frequency_response,
    scaled_system,
    unscale_reduced,
)
from rompc_core.systems import SystemShapeError

OMEGAS = np.logspace(-2, 3, 50)


def test_scaling_makes_every_output_channel_accurate():
    plate = split_algebraic(heat_plate(30, 30))
    units = np.array([1e-6, 1.0, 1.0, 1e3])  # one sensor in MK, the mean in mK
    sys = replace(plate, C=units[:, None] * plate.C, D=units[:, None] * plate.D)
    g = frequency_response(sys, OMEGAS)
    peak = np.abs(g).max(axis=(0, 2))  # each channel's size
    plain = balanced_truncation(sys, order=8).reduced
    bt = balanced_truncation(scaled_system(sys, [1.0], peak), order=8)
    scaled = unscale_reduced(bt.reduced, [1.0], peak)
    rel_plain = np.abs(frequency_response(plain, OMEGAS) - g).max(axis=(0, 2)) / peak
    rel_scaled = np.abs(frequency_response(scaled, OMEGAS) - g).max(axis=(0, 2)) / peak
    # the bound of the scaled reduction is one on each channel's relative error
    assert rel_scaled.max() <= bt.error_bound
    # unscaled, the states go to the big channel and the small ones are 10x worse
    assert rel_scaled.max() <= 0.2 * rel_plain.max(), (rel_scaled, rel_plain)
    assert rel_plain.argmax() != 3  # the worst channel is not the numerically big one


def test_bad_scales_are_named():
    plate = split_algebraic(heat_plate(4, 4))
    with pytest.raises(SystemShapeError, match="output_size must be 4 positive"):
        scaled_system(plate, [1.0], [1.0, 0.0, 1.0, 1.0])
    with pytest.raises(SystemShapeError, match="input_scale must be 1 positive"):
        scaled_system(plate, [1.0, 2.0], np.ones(4))
