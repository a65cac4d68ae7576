"""The backward-Euler FOM as a 6-state rigid-body recursion plus a fluid convolution.

For the FOM of eqs. (5)-(6) in descriptor form, inputs and disturbances enter only
the rigid-body rows and the fluid enters them only through ``P0 w``.  With the step
matrix ``S = E - h A`` split into rigid (6) and fluid blocks, block elimination of a
backward-Euler step gives exactly

    Sigma q_{k+1} = E_11 q_k + h B_1 u_k + h B_d1 d_k - R w_k,
    w_{k+1} = Phi_w w_k - Y q_{k+1},     Phi_w = S22^-1 A0,  Y = S22^-1 S21,
    R = S12 S22^-1 A0,                   Sigma = S11 - S12 Y,

and so ``R w_k = R Phi_w^k w_0 - sum_{i=1..k} F_{k-i} q_i`` with the kernel
``F_l = R Phi_w^l Y`` (6 x 6, only the three load rows nonzero).  ``R Phi_w^l`` is
propagated as three rows by transposed solves with the nested-dissection LU of
``S22`` until the kernel has decayed to ``rel_tol`` of its peak (the fluid's slowest
mode is about -4 1/s: about 700 lags of 0.01 s for 1e-14 on the section and the
wing).  This is the same backward Euler, rearranged: used by the constraint
tightening (impulse responses of the closed loop) and by
:class:`rompc_core.plant.ConvolutionPlant` (a plant step that costs a 6 x 6L product
instead of a sparse solve).

Two chains (``workers=2``, the default).  The chain is sequential and each of its
solves runs on one core (SuperLU's triangular solves are serial, and the pipeline
pins BLAS to one thread; with 3 right-hand sides a threaded BLAS would not help), so
the second core is used by a split by hand: ``F_{a+b} = psi_a chi_b`` with
``psi_a = R Phi_w^a`` (transposed solves, as above) and ``chi_b = Phi_w^b Y``
(forward solves ``chi_{b+1} = S22^-1 A0 chi_b`` on the nonzero columns of ``Y``,
those of ``S21``: four on our meshes).  The two chains step in lockstep, one solve in
this thread and one in a worker thread, and step ``a`` of both gives ``F_{2a-1} = psi_a
chi_{a-1}`` and ``F_{2a} = psi_a chi_a``: two lags per pair of concurrent solves.  A
thread suffices because SuperLU's ``solve`` releases the GIL (scipy wraps
``gstrs`` in ``PyEval_SaveThread``), and two solves at once on one factorisation are
safe (they only read ``L``, ``U`` and the permutations, with work arrays of their
own; the results are those of serial solves bit for bit).  Measured on the 3-D
wing (docs/benchmarks.md, "The fluid kernel's two chains"): two threads solve on one
factorisation 1.7-2.2 times as fast as one, and the kernel takes half the time.

The schedule is fixed, so the split's numbers do not depend on which thread finishes
first (the same bits on every run); they differ from the single chain's by round-off
(2e-15 of the peak on the wing).  The lags come out in order and the stopping rule is
the single chain's, lag by lag; the split stops at another lag only if some lag's
``max |F_l| / peak`` lies within that round-off of ``rel_tol`` (then not necessarily
the next lag: the rule stops where the oscillating kernel first dips below
``rel_tol``).  ``workers=1`` is the single chain, the numbers it always gave.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from rompc_core.gust import AIR_RATE_COLUMNS, gust_input
from rompc_core.sparse_lu import OrderedLU, check_order
from rompc_core.systems import DescriptorSystem
from rompc_core.vehicle import N_RIGID


@dataclass
class FluidKernel:
    """The backward-Euler FOM split into a 6-state rigid recursion and a fluid kernel."""

    sigma: np.ndarray  # 6 x 6 Schur complement
    e11: np.ndarray  # 6 x 6
    hb1: np.ndarray  # 6 x m
    hbw1: np.ndarray  # 6 x 3
    f: np.ndarray  # (lags, 6, 6) kernel F_l (rows 3..5 nonzero)
    truncation: float  # max |F_l| of the last kept lag / max |F|
    seconds: float
    load_rows: np.ndarray  # rigid rows the fluid enters (3..5)
    lu: object = None  # OrderedLU of S22 (kept for free responses of a fluid state)
    y: np.ndarray | None = None  # S22^-1 S21
    s12_rows: np.ndarray | None = None  # S12[load_rows], dense (3 x n_CFD)
    e22: object = None  # A0 block of E (sparse)

    @property
    def lags(self) -> int:
        return int(self.f.shape[0])

    def free_response(self, w0: np.ndarray, steps: int) -> np.ndarray:
        """``R Phi_w^k w_0`` for k = 0..steps-1 (steps x 6): the loads of an initial
        fluid state, by forward solves (zero after the kernel has decayed)."""
        out = np.zeros((steps, N_RIGID))
        w = np.asarray(w0, dtype=float)
        for k in range(steps):
            aw = self.e22 @ w
            z = self.lu.solve(aw)
            out[k, self.load_rows] = self.s12_rows @ z
            w = z
        return out


def fluid_kernel(
    fom: DescriptorSystem,
    h: float,
    order: np.ndarray,
    max_lags: int,
    rel_tol: float = 1e-14,
    workers: int = 2,
) -> FluidKernel:
    """Kernel ``F_l = R Phi_w^l Y`` of the module docstring, until it decays to ``rel_tol``.

    ``order``: the fluid order of the model's sparse LU (:mod:`rompc_core.sparse_lu`).
    ``workers``: 1 for the single chain of transposed solves; 2 (or more, which add
    nothing) for the two-chain split of the module docstring, the same kernel to
    round-off in about half the time on two cores.
    """
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"fluid_kernel: workers must be an integer >= 1, got {workers!r}")
    t0 = time.perf_counter()
    s = (fom.E - h * fom.A).tocsr()
    e = fom.E.tocsr()
    s11 = s[:N_RIGID, :N_RIGID].toarray()
    s12 = s[:N_RIGID, N_RIGID:].tocsr()
    s21 = s[N_RIGID:, :N_RIGID].toarray()
    s22 = s[N_RIGID:, N_RIGID:]
    e22 = e[N_RIGID:, N_RIGID:].tocsr()
    if e[:N_RIGID, N_RIGID:].nnz or e[N_RIGID:, :N_RIGID].nnz:
        raise ValueError("fluid_kernel: E must be block diagonal (rigid, fluid)")
    rows = np.flatnonzero(np.abs(s12).sum(axis=1).A1 > 0.0)
    lu = OrderedLU(s22, check_order(order, s22.shape[0]))
    y = lu.solve(s21)
    sigma = s11 - (s12 @ y)
    # psi_0^T = E22^T S22^-T S12[rows]^T; psi_{l+1}^T = E22^T S22^-T psi_l^T
    psi_t = e22.T @ lu.solve(s12[rows].toarray().T, trans="T")
    if workers > 1 and max_lags > 1:
        kernels, truncation = _split_chains(lu, e22, psi_t, y, max_lags, rel_tol)
    else:
        kernels, truncation = _serial_chain(lu, e22, psi_t, y, max_lags, rel_tol)
    f = np.zeros((len(kernels), N_RIGID, N_RIGID))
    f[:, rows, :] = np.asarray(kernels)
    hb = h * fom.B
    hbw = h * fom.Bw if fom.Bw is not None else np.zeros((fom.n, 0))
    if np.any(hb[N_RIGID:]) or np.any(hbw[N_RIGID:]):
        raise ValueError("fluid_kernel: inputs and disturbances must enter the rigid rows only")
    return FluidKernel(
        sigma=sigma,
        e11=e[:N_RIGID, :N_RIGID].toarray(),
        hb1=hb[:N_RIGID],
        hbw1=hbw[:N_RIGID],
        f=f,
        truncation=float(truncation),
        seconds=time.perf_counter() - t0,
        load_rows=rows,
        lu=lu,
        y=y,
        s12_rows=s12[rows].toarray(),
        e22=e22,
    )


def _serial_chain(lu, e22, psi_t, y, max_lags, rel_tol):
    """``F_l = psi_l Y`` with ``psi_{l+1} = psi_l Phi_w`` by transposed solves, one chain."""
    kernels = []
    peak = 0.0
    truncation = np.inf
    for _ in range(max_lags):
        f_l = psi_t.T @ y  # (len(rows), 6)
        size = float(np.max(np.abs(f_l)))
        peak = max(peak, size)
        kernels.append(f_l)
        if peak > 0.0 and size <= rel_tol * peak and len(kernels) > 10:
            truncation = size / peak
            break
        psi_t = e22.T @ lu.solve(psi_t, trans="T")
    else:
        truncation = float(np.max(np.abs(kernels[-1]))) / peak if peak else 0.0
    return kernels, truncation


class _Lags:
    """The kernel lag by lag, in order, with the serial chain's stopping rule."""

    def __init__(self, max_lags: int, rel_tol: float) -> None:
        self.max_lags, self.rel_tol = max_lags, rel_tol
        self.kernels: list[np.ndarray] = []
        self.peak = 0.0
        self.truncation = np.inf

    def add(self, f_l: np.ndarray) -> bool:
        """Append the next lag; True when the kernel is complete (decayed, or max_lags)."""
        size = float(np.max(np.abs(f_l)))
        self.peak = max(self.peak, size)
        self.kernels.append(f_l)
        if self.peak > 0.0 and size <= self.rel_tol * self.peak and len(self.kernels) > 10:
            self.truncation = size / self.peak
            return True
        if len(self.kernels) >= self.max_lags:
            self.truncation = size / self.peak if self.peak else 0.0
            return True
        return False


def _forward_step(lu: OrderedLU, e22, chi: np.ndarray) -> np.ndarray:
    """``Phi_w chi = S22^-1 A0 chi`` (forward solve)."""
    return lu.solve(e22 @ chi)


def _split_chains(lu, e22, psi_t, y, max_lags, rel_tol):
    """``F_{a+b} = psi_a chi_b`` (module docstring): ``psi_a = R Phi_w^a`` by transposed
    solves in this thread and ``chi_b = Phi_w^b Y`` by forward solves in another, in
    lockstep; step ``a`` of both gives ``F_{2a-1} = psi_a chi_{a-1}`` and
    ``F_{2a} = psi_a chi_a``."""
    cols = np.flatnonzero(np.any(y != 0.0, axis=0))  # Y's zero columns stay zero
    chi = y[:, cols]
    e22t = e22.T
    lags = _Lags(max_lags, rel_tol)

    def lag(p_t: np.ndarray, c: np.ndarray) -> np.ndarray:
        f_l = np.zeros((p_t.shape[1], y.shape[1]))
        f_l[:, cols] = p_t.T @ c
        return f_l

    if lags.add(psi_t.T @ y):  # F_0, as the serial chain forms it
        return lags.kernels, lags.truncation
    with ThreadPoolExecutor(1) as pool:
        while True:
            # the last lag under max_lags may need psi_a only
            ahead = (
                pool.submit(_forward_step, lu, e22, chi)
                if len(lags.kernels) + 1 < max_lags
                else None
            )
            psi_t = e22t @ lu.solve(psi_t, trans="T")
            if lags.add(lag(psi_t, chi)):
                break
            chi = ahead.result()
            if lags.add(lag(psi_t, chi)):
                break
    return lags.kernels, lags.truncation


def gust_rows(fom: DescriptorSystem, kernel: FluidKernel, h: float) -> np.ndarray:
    """``hBg_1 - S12 Y P`` (6 x 2): the gust's instantaneous term of the kernel recursion.

    With the gust input ``Bg`` of :mod:`rompc_core.gust` held over the substep, the fluid
    rows read ``S21 (q_{k+1} - P g_k) + S22 w_{k+1} = A0 w_k`` (``h Bg_2 = S21 P``, ``P``
    puts ``g`` at the air-rate states 3, 4): the fluid sees the air-relative rigid state
    ``q_air = q - P g``, so the convolution runs over ``q_air``, and eliminating
    ``w_{k+1}`` leaves ``Sigma q_{k+1} = ... + (h Bg_1 - S12 Y P) g_k`` with
    ``S12 Y = S11 - Sigma`` (docs/landing.md, section 2).
    """
    bg = gust_input(fom)
    a11 = fom.A.tocsr()[:N_RIGID, :N_RIGID].toarray()
    s11 = kernel.e11 - h * a11
    return h * bg[:N_RIGID] - (s11 - kernel.sigma)[:, AIR_RATE_COLUMNS]
