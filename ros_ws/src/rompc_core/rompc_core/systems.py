"""Linear time-invariant models in descriptor form, the one model type of the pipeline.

``E x' = A x + B u + Bw w``, ``y = C x + D u + Dw w``: our CFD-based FOM (eqs. 5-6, written
with ``E = diag(I, M, A0)`` so that nothing is inverted) and a user's imported model
are both a :class:`DescriptorSystem`, and the reductor, the synthesis steps and the
plant take it.  ``E`` and ``A`` are sparse; ``B``, ``Bw``, ``C``, ``D`` dense (few
inputs and outputs); ``Dw`` is the disturbances' own feed-through (zero unless a model
has one, e.g. after eliminating algebraic equations that disturbances enter).  ``E`` may
be singular (algebraic rows); see
:mod:`offline.model_import` for what is supported then.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp


class SystemShapeError(ValueError):
    """Matrices of a system do not fit together; the message names them."""


def _as_sparse(name: str, mat) -> sp.csr_matrix:
    out = sp.csr_matrix(mat, dtype=float)
    if not np.all(np.isfinite(out.data)):
        raise SystemShapeError(f"{name} has non-finite entries")
    return out


def _as_dense(name: str, mat, rows: int | None = None) -> np.ndarray:
    out = np.asarray(mat.toarray() if sp.issparse(mat) else mat, dtype=float)
    if out.ndim == 1:
        out = out.reshape(-1, 1) if rows is None or out.size == rows else out.reshape(1, -1)
    if out.ndim != 2:
        raise SystemShapeError(f"{name} must be a matrix, got an array of shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise SystemShapeError(f"{name} has non-finite entries")
    return out


@dataclass
class DescriptorSystem:
    """``E x' = A x + B u + Bw w``, ``y = C x + D u + Dw w`` (continuous time)."""

    E: sp.csr_matrix
    A: sp.csr_matrix
    B: np.ndarray
    C: np.ndarray
    Bw: np.ndarray | None = None
    D: np.ndarray | None = None
    input_names: list[str] = field(default_factory=list)
    output_names: list[str] = field(default_factory=list)
    disturbance_names: list[str] = field(default_factory=list)
    Dw: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.A = _as_sparse("A", self.A)
        self.E = _as_sparse("E", self.E)
        n = self.A.shape[0]
        if self.A.shape != (n, n):
            raise SystemShapeError(f"A must be square, got {self.A.shape}")
        if self.E.shape != (n, n):
            raise SystemShapeError(f"E must be {n} x {n} like A, got {self.E.shape}")
        self.B = _as_dense("B", self.B, rows=n)
        if self.B.shape[0] != n:
            raise SystemShapeError(f"B must have {n} rows like A, got {self.B.shape}")
        self.C = _as_dense("C", self.C)
        if self.C.shape[1] != n:
            raise SystemShapeError(f"C must have {n} columns like A, got {self.C.shape}")
        if self.Bw is not None:
            self.Bw = _as_dense("Bw", self.Bw, rows=n)
            if self.Bw.shape[0] != n:
                raise SystemShapeError(f"Bw must have {n} rows like A, got {self.Bw.shape}")
        if self.D is None:
            self.D = np.zeros((self.C.shape[0], self.B.shape[1]))
        self.D = _as_dense("D", self.D)
        if self.D.shape != (self.C.shape[0], self.B.shape[1]):
            raise SystemShapeError(
                f"D must be {self.C.shape[0]} x {self.B.shape[1]} (outputs x inputs), "
                f"got {self.D.shape}"
            )
        if self.Bw is None:
            if self.Dw is not None and np.any(self.Dw):
                raise SystemShapeError("Dw is given but Bw is not (no disturbance inputs)")
            self.Dw = None
        else:
            q = self.Bw.shape[1]
            self.Dw = np.zeros((self.C.shape[0], q)) if self.Dw is None else self.Dw
            self.Dw = _as_dense("Dw", self.Dw)
            if self.Dw.shape != (self.C.shape[0], q):
                raise SystemShapeError(
                    f"Dw must be {self.C.shape[0]} x {q} (outputs x disturbances), "
                    f"got {self.Dw.shape}"
                )
        for names, size, what in (
            (self.input_names, self.m, "input_names"),
            (self.output_names, self.p, "output_names"),
        ):
            if names and len(names) != size:
                raise SystemShapeError(f"{what} has {len(names)} entries, expected {size}")

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        return int(self.B.shape[1])

    @property
    def p(self) -> int:
        return int(self.C.shape[0])

    @property
    def n_disturbances(self) -> int:
        return 0 if self.Bw is None else int(self.Bw.shape[1])

    def with_disturbances_as_inputs(self) -> DescriptorSystem:
        """The same model with inputs ``[u; w]``: ``B = [B, Bw]``, ``D = [D, Dw]``."""
        if self.Bw is None:
            return self
        return DescriptorSystem(
            E=self.E,
            A=self.A,
            B=np.hstack([self.B, self.Bw]),
            C=self.C,
            D=np.hstack([self.D, self.Dw]),
            input_names=list(self.input_names) + list(self.disturbance_names)
            if self.input_names and self.disturbance_names
            else [],
            output_names=list(self.output_names),
        )


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(exp(A dt), int_0^dt exp(A s) ds B)``."""
    n, m = b.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    phi = sla.expm(aug * dt)
    return phi[:n, :n], phi[:n, n:]
