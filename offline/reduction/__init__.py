"""Model reduction (paper III.E, V.A): balanced truncation with a static correction
(exact steady-state gain), and with the unstable part of a model kept exactly."""

from offline.reduction.balanced_truncation import BTResult, balanced_truncation
from offline.reduction.errors import ADIConvergenceError, UnstableSystemError
from offline.reduction.frequency_response import (
    frequency_response,
    hinf_error_on_grid,
    transfer_function,
)
from offline.reduction.lr_adi import (
    LowRankGramian,
    compress_columns,
    lr_adi,
    lr_adi_gramians,
    lr_adi_result,
    penzl_shifts,
)
from offline.reduction.scaling import scaled_system, unscale_reduced
from offline.reduction.shifted_solver import ShiftedSolver
from offline.reduction.static_correction import static_correction
from offline.reduction.unstable_part import (
    UnstablePart,
    balanced_truncation_keeping_unstable,
    find_unstable_part,
)

__all__ = [
    "ADIConvergenceError",
    "BTResult",
    "LowRankGramian",
    "ShiftedSolver",
    "UnstablePart",
    "UnstableSystemError",
    "balanced_truncation",
    "balanced_truncation_keeping_unstable",
    "compress_columns",
    "find_unstable_part",
    "frequency_response",
    "hinf_error_on_grid",
    "lr_adi",
    "lr_adi_gramians",
    "lr_adi_result",
    "penzl_shifts",
    "scaled_system",
    "static_correction",
    "transfer_function",
    "unscale_reduced",
]
