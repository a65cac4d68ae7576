"""Model reduction of the fluid subsystem (paper III.E, V.A): balanced truncation
with a static correction (exact steady-state gain)."""

from offline.reduction.balanced_truncation import (
    ADIConvergenceError,
    BTResult,
    LowRankGramian,
    ShiftedSolver,
    UnstableSystemError,
    balanced_truncation,
    compress_columns,
    lr_adi,
    lr_adi_gramians,
    lr_adi_result,
    penzl_shifts,
)
from offline.reduction.frequency_response import (
    frequency_response,
    hinf_error_on_grid,
    transfer_function,
)
from offline.reduction.static_correction import static_correction

__all__ = [
    "ADIConvergenceError",
    "BTResult",
    "LowRankGramian",
    "ShiftedSolver",
    "UnstableSystemError",
    "balanced_truncation",
    "compress_columns",
    "frequency_response",
    "hinf_error_on_grid",
    "lr_adi",
    "lr_adi_gramians",
    "lr_adi_result",
    "penzl_shifts",
    "static_correction",
    "transfer_function",
]
