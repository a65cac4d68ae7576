"""The data of the ROMPC quadratic program (paper eq. 14) and one solution of it.

:class:`MPCData` validates the ZOH ROM, the weights, the horizon, the tightened state,
input and terminal rows and the optional rows between samples; every bad field is a
``ValueError`` naming it.  :class:`MPCSolution` is what :class:`rompc_core.mpc.ROMPC`
returns per solve.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _matrix(name: str, value, shape: tuple[int | None, int | None]) -> np.ndarray:
    """``value`` as a finite float matrix of ``shape`` (None = any size)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or any(e is not None and e != s for e, s in zip(shape, arr.shape)):
        want = " x ".join("*" if e is None else str(e) for e in shape)
        raise ValueError(f"MPCData.{name} must be a {want} matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCData.{name} must be finite (has NaN or inf entries)")
    return arr


def _vector(name: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or arr.size != size:
        raise ValueError(f"MPCData.{name} must be a vector of length {size}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"MPCData.{name} must be finite (has NaN or inf entries)")
    return arr


def _symmetric(name: str, arr: np.ndarray, definite: bool) -> np.ndarray:
    scale = max(1.0, float(np.max(np.abs(arr))))
    if np.max(np.abs(arr - arr.T)) > 1e-9 * scale:
        raise ValueError(f"MPCData.{name} must be symmetric")
    arr = 0.5 * (arr + arr.T)
    low = float(np.min(np.linalg.eigvalsh(arr)))
    if (definite and low <= 0.0) or low < -1e-10 * scale:
        kind = "positive definite" if definite else "positive semidefinite"
        raise ValueError(f"MPCData.{name} must be {kind} (smallest eigenvalue {low:.3g})")
    return arr


@dataclass
class MPCData:
    """Data of the QP (eq. 14); the constraint right-hand sides are the tightened ones."""

    A: np.ndarray  # (n, n) ZOH model x+ = A x + B u
    B: np.ndarray  # (n, m)
    Q: np.ndarray  # (n, n) stage state weight, symmetric PSD
    R: np.ndarray  # (m, m) stage input weight, symmetric PD
    P: np.ndarray  # (n, n) terminal weight, symmetric PSD
    N: int  # horizon
    hx: np.ndarray  # (p, n) state rows, hx x <= hx_rhs
    hx_rhs: np.ndarray  # (p,)
    hu: np.ndarray  # (q, m) input rows, hu u <= hu_rhs
    hu_rhs: np.ndarray  # (q,)
    Gf: np.ndarray  # (r, n) terminal set rows, Gf x_N <= gf
    gf: np.ndarray  # (r,)
    K_t: np.ndarray | None = field(default=None)  # (m, n) terminal law, for the shift
    # (S-1, n, n), (S-1, n, m): the nominal at substep s of a step, A_s x_i + B_s u_i
    sub_A: np.ndarray | None = field(default=None)
    sub_B: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        self.A = _matrix("A", self.A, (None, None))
        n = self.A.shape[0]
        self.A = _matrix("A", self.A, (n, n))
        self.B = _matrix("B", self.B, (n, None))
        m = self.B.shape[1]
        self.Q = _symmetric("Q", _matrix("Q", self.Q, (n, n)), definite=False)
        self.R = _symmetric("R", _matrix("R", self.R, (m, m)), definite=True)
        self.P = _symmetric("P", _matrix("P", self.P, (n, n)), definite=False)
        if isinstance(self.N, bool) or int(self.N) != self.N or self.N < 1:
            raise ValueError(f"MPCData.N must be a positive integer horizon, got {self.N!r}")
        self.N = int(self.N)
        self.hx = _matrix("hx", self.hx, (None, n))
        self.hx_rhs = _vector("hx_rhs", self.hx_rhs, self.hx.shape[0])
        self.hu = _matrix("hu", self.hu, (None, m))
        self.hu_rhs = _vector("hu_rhs", self.hu_rhs, self.hu.shape[0])
        self.Gf = _matrix("Gf", self.Gf, (None, n))
        self.gf = _vector("gf", self.gf, self.Gf.shape[0])
        if self.K_t is not None:
            self.K_t = _matrix("K_t", self.K_t, (m, n))
        if (self.sub_A is None) != (self.sub_B is None):
            raise ValueError("MPCData.sub_A and MPCData.sub_B must be given together")
        if self.sub_A is not None:
            self.sub_A = np.asarray(self.sub_A, dtype=float)
            self.sub_B = np.asarray(self.sub_B, dtype=float)
            k = self.sub_A.shape[0] if self.sub_A.ndim == 3 else -1
            for name, arr, shape in (
                ("sub_A", self.sub_A, (k, n, n)),
                ("sub_B", self.sub_B, (k, n, m)),
            ):
                if k < 0 or arr.shape != shape or not np.all(np.isfinite(arr)):
                    raise ValueError(
                        f"MPCData.{name} must be a finite stack of shape (S-1, {shape[1]}, "
                        f"{shape[2]}), got {arr.shape}"
                    )

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def n_sub(self) -> int:
        """Substeps between samples with state rows (``S - 1``; 0 without them)."""
        return 0 if self.sub_A is None else int(self.sub_A.shape[0])


@dataclass
class MPCSolution:
    """One solve of eq. (14); use the plan only when ``ok``."""

    u0: np.ndarray  # (m,) first input u*_{k|k}
    x_plan: np.ndarray  # (N+1, n), re-simulated from x0 with u_plan
    u_plan: np.ndarray  # (N, m)
    ok: bool
    status: str
    iterations: int  # solver iterations (ADMM or active-set)
    solve_seconds: float  # wall time of the whole call
    cost: float  # objective of eq. (14) for this plan, x0 term included
    max_violation: float  # max over all inequality rows of (row . z - rhs)+, own units
