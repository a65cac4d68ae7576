"""The reduction's error types."""

from __future__ import annotations


class UnstableSystemError(ValueError):
    """The pencil ``(A, E)`` is not stable (ADI diverged or found an eigenvalue in Re > 0);
    ``eigenvalue`` is the one found, when one was."""

    def __init__(self, message: str, eigenvalue: complex | None = None) -> None:
        super().__init__(message)
        self.eigenvalue = eigenvalue


class ADIConvergenceError(RuntimeError):
    """The low-rank ADI iteration did not reach its tolerance within ``max_iter`` steps."""
