"""Verification of the CFD model: the checks the report and the tests share.

* free-stream preservation on a rigidly moving mesh (discrete GCL);
* exact Jacobians against central finite differences of the nonlinear residual;
* linear against nonlinear load change for a small pitch step;
* steady lift slope against Joukowski/thin-airfoil theory with Prandtl-Glauert;
* stability of the fluid subsystem ``-A0^{-1} H0`` (sparse shift-invert).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.cfd.linearise import LinearAeroModel
from offline.cfd.steady import SteadyOptions, SteadySolver
from offline.shift_threads import map_shifts
from rompc_core.euler.derivatives import NondimensionalDerivatives
from rompc_core.euler.residual import EulerResidual
from rompc_core.sparse_lu import OrderedLU


def freestream_residual(problem: EulerResidual, xi: np.ndarray, xi_dot: np.ndarray) -> float:
    """Largest cell residual of uniform flow on the moved mesh, relative to ``p_inf`` x perimeter.

    ``problem`` should have ``wall="farfield"``: a uniform stream is not a solution
    next to a wall, but it must be one of the discrete ALE scheme everywhere else.
    """
    res = problem.residual(problem.freestream_state(), xi, xi_dot)
    scale = problem.q_inf[3] * problem.cell_perimeter()
    return float(np.max(np.abs(res) / scale[None]))


def _derivative_fd(fun, h: float) -> np.ndarray:
    """Fourth-order central difference of ``fun(s)`` at ``s = 0``."""
    return (8.0 * (fun(h) - fun(-h)) - (fun(2 * h) - fun(-2 * h))) / (12.0 * h)


def jacobian_errors(
    problem: EulerResidual,
    w: np.ndarray,
    d: NondimensionalDerivatives,
    rng: np.random.Generator,
    n_dirs: int = 3,
    rel_step: float = 1e-5,
    xi_step: float = 1e-3,
) -> dict:
    """Relative error ``||J v - FD(v)|| / ||J v||`` of every derivative, worst of ``n_dirs``.

    Fourth-order central differences of the nonlinear residual and loads along random
    directions.  State and rate directions use ``rel_step`` (a larger step would not
    resolve the smooth ``|.|`` of the flux, whose width is 1e-3 c); the displacement
    directions use ``xi_step``, since the residual depends smoothly on them and a larger
    step keeps the round-off of the O(1) face fluxes out of the quotient.  The
    quotient's own error is then ~1e-8 or less, so what is measured bounds the error
    of the complex-step Jacobians from above.
    """
    zero = np.zeros(3)
    out: dict[str, float] = {}

    def worst(name: str, exact: np.ndarray, approx: np.ndarray) -> None:
        err = float(np.linalg.norm(exact - approx) / max(np.linalg.norm(exact), 1e-300))
        out[name] = max(out.get(name, 0.0), err)

    vec = problem.to_vector
    for _ in range(n_dirs):
        v = rng.standard_normal(problem.shape) * np.abs(w)
        worst(
            "dF_dw",
            d.dF_dw @ vec(v),
            _derivative_fd(lambda s, v=v: vec(problem.residual(w + s * v)), rel_step),
        )
        worst(
            "dL_dw",
            d.dL_dw @ vec(v),
            _derivative_fd(lambda s, v=v: problem.loads(w + s * v), rel_step),
        )
        dxi = rng.standard_normal(3)
        worst(
            "dF_dxi",
            d.dF_dxi @ dxi,
            _derivative_fd(lambda s, x=dxi: vec(problem.residual(w, s * x, zero)), xi_step),
        )
        worst(
            "dL_dxi",
            d.dL_dxi @ dxi,
            _derivative_fd(lambda s, x=dxi: problem.loads(w, s * x, zero), xi_step),
        )
        worst(
            "dF_dxidot",
            d.dF_dxidot @ dxi,
            _derivative_fd(lambda s, x=dxi: vec(problem.residual(w, zero, s * x)), rel_step),
        )
        worst(
            "dL_dxidot",
            d.dL_dxidot @ dxi,
            _derivative_fd(lambda s, x=dxi: problem.loads(w, zero, s * x), rel_step),
        )
    out["max"] = max(out.values())
    return out


def linear_load_change(
    d: NondimensionalDerivatives, xi: np.ndarray, lu: OrderedLU | None = None
) -> np.ndarray:
    """Steady load change of the linear model for a static displacement ``xi`` (solver units)."""
    if lu is None:
        lu = OrderedLU(d.dF_dw)  # no grid given: COLAMD with pivoting
    dw = -lu.solve(d.dF_dxi @ xi)
    return d.dL_dw @ dw + d.dL_dxi @ xi


@dataclass
class LinearVsNonlinear:
    dtheta: float
    linear: np.ndarray
    nonlinear: np.ndarray
    force_rel_err: float
    moment_rel_err: float


def linear_vs_nonlinear(
    problem: EulerResidual,
    w0: np.ndarray,
    d: NondimensionalDerivatives,
    dtheta: float = np.radians(0.1),
    lu: OrderedLU | None = None,
    options: SteadyOptions | None = None,
) -> LinearVsNonlinear:
    """Load change for a static nose-up step ``dtheta``: linear model against a nonlinear solve."""
    xi = np.array([0.0, 0.0, dtheta])
    solver = SteadySolver(options)
    if lu is not None:
        solver.adopt(lu)  # the Jacobian at trim: chord steps suffice for a small step
    steady = solver.solve(problem, w0=w0, xi=xi)
    nonlinear = problem.loads(steady.w, xi) - problem.loads(w0)
    linear = linear_load_change(d, xi, lu)
    f_err = np.linalg.norm(linear[:2] - nonlinear[:2]) / np.linalg.norm(nonlinear[:2])
    m_err = abs(linear[2] - nonlinear[2]) / abs(nonlinear[2])
    return LinearVsNonlinear(dtheta, linear, nonlinear, float(f_err), float(m_err))


def lift_slope_theory(mach: float, thickness: float) -> float:
    """``2 pi (1 + 4/(3 sqrt 3) t/c) / sqrt(1 - M^2)`` per rad.

    Thin-airfoil slope 2 pi, Joukowski's thickness correction (exact for Joukowski
    sections of thickness ratio t/c, within 1 % of panel methods for NACA 00xx) and
    the Prandtl-Glauert compressibility factor.
    """
    return 2.0 * np.pi * (1.0 + 4.0 / (3.0 * np.sqrt(3.0)) * thickness) / np.sqrt(1.0 - mach**2)


def lift_slope(
    problem: EulerResidual, d: NondimensionalDerivatives, lu: OrderedLU | None = None
) -> float:
    """Steady ``dC_L / d alpha`` per rad from the linear model (rotation of the body)."""
    alpha = problem.flow.alpha
    dl = linear_load_change(d, np.array([0.0, 0.0, 1.0]), lu)
    lift = dl[1] * np.cos(alpha) - dl[0] * np.sin(alpha)
    return float(lift / (0.5 * problem.flow.mach**2))


def fluid_eigenvalues(
    model: LinearAeroModel,
    shifts_per_s: tuple[float, ...] = (0.0, 30.0, 100.0, 300.0),
    k: int = 6,
    order: np.ndarray | None = None,
    ncv: int = 40,
    workers: int = 2,
) -> np.ndarray:
    """Eigenvalues of ``-A0^{-1} H0`` (1/s) nearest to shifts ``i w`` on the imaginary axis.

    Sparse shift-invert (ARPACK on ``(J - i w I)^{-1}``, one sparse LU per shift) finds
    the ``k`` eigenvalues closest to each shift; sweeping the shifts up the imaginary
    axis (the spectrum is symmetric about the real axis) finds the least-damped modes
    near those frequencies.  This is evidence, not a bound on the whole spectrum: a
    mode far from every shift is not seen.  Returns the union sorted by decreasing
    real part.

    ``order``: factorise ``J - i w I`` in this fluid order (the mesh's nested
    dissection, :func:`rompc_core.sparse_lu.grid_permutation`; on the default mesh 109 s against 157 s
    for letting ARPACK call SuperLU with COLAMD, same eigenvalues to 6e-8, one run at
    load ~11) instead of letting ARPACK call SuperLU itself.

    ``ncv``: ARPACK's Krylov basis (its default is ``max(2k + 1, 20)``). 40 takes fewer
    restarts: on the default model 537-566 shift-invert solves against 671, 43 s against
    57 s, the same eigenvalues to 1.2e-8 relative (two runs each, a second job on the
    machine, 2026-12-24). The shifts run in up to ``workers`` threads
    (:func:`offline.shift_threads.map_shifts`).
    """
    jac = (-sp.diags(1.0 / model.A0) @ model.H0).tocsc()

    def near(w: float) -> np.ndarray:
        op = jac if w == 0.0 else jac.astype(complex)
        sigma = 1j * w if w else 0.0
        opinv = None
        if order is not None:
            shifted = op - sigma * sp.identity(op.shape[0], dtype=op.dtype, format="csc")
            lu = OrderedLU(shifted, order)
            opinv = spla.LinearOperator(op.shape, matvec=lu.solve, dtype=op.dtype)
        return spla.eigs(
            op, k=k, sigma=sigma, which="LM", return_eigenvectors=False, tol=1e-8, OPinv=opinv,
            ncv=min(ncv, op.shape[0] - 1), rng=np.random.default_rng(0),  # seeded start vector
        )  # fmt: skip

    found = map_shifts(near, shifts_per_s, jac.shape[0], workers)
    lam = np.concatenate(found)
    lam = lam[lam.imag >= -1e-9 * np.abs(lam)]  # one of each conjugate pair
    lam = np.unique(np.round(lam, 8))
    return lam[np.argsort(-lam.real)]
