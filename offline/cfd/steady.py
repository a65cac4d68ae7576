"""Steady state of the Euler residual by Newton's method with pseudo-transient continuation.

Each iteration solves ``(A / dt_k + J) dw = -F(w)`` with the exact Jacobian ``J``
(:mod:`rompc_core.euler.jacobian`) by sparse LU in nested-dissection order
(:mod:`rompc_core.sparse_lu`), for the 2-D section and the 3-D wing alike (what the
solver needs of a residual is :class:`Discretisation`); ``dt_k`` is the local time step times a
CFL number that grows by switched evolution relaxation, ``CFL_{k+1} = CFL_k
||F_{k-1}|| / ||F_k||`` (Mulder & van Leer 1985), so the iteration turns into pure
Newton (quadratic convergence) once the residual falls.  Convergence is measured
relative to the residual of the uniform free stream on the same mesh.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from offline.cfd.mesh import Mesh, build_mesh, coarser, prolong
from rompc_core.euler.gas import primitive
from rompc_core.euler.residual import EulerResidual
from rompc_core.sparse_lu import OrderedLU

log = logging.getLogger(__name__)


class SteadySolveError(RuntimeError):
    """The steady solve did not reach its tolerance."""


@dataclass(frozen=True)
class SteadyOptions:
    """Newton/PTC settings.

    ``rel_tol`` on ||F|| / ||F(free stream)||; ``cfl_start`` from the free stream,
    ``cfl_warm`` from a given (nearby, converged) initial state.
    """

    rel_tol: float = 1e-11
    max_iter: int = 60
    cfl_start: float = 20.0
    cfl_warm: float = 1e4
    cfl_max: float = 1e12

    def __post_init__(self) -> None:
        if not 0.0 < self.rel_tol < 1.0:
            raise ValueError(f"steady.rel_tol must be in (0, 1), got {self.rel_tol}")
        if self.max_iter < 1:
            raise ValueError(f"steady.max_iter must be >= 1, got {self.max_iter}")
        if not 0.0 < self.cfl_start <= self.cfl_max:
            raise ValueError(f"steady.cfl_start must be in (0, cfl_max], got {self.cfl_start}")


@dataclass
class SteadyResult:
    w: np.ndarray
    iterations: int
    rel_residual: float
    history: list[float] = field(default_factory=list)
    seconds: float = 0.0


class Discretisation(Protocol):
    """What the steady solver needs of a residual: the 2-D section's
    (:class:`rompc_core.euler.residual.EulerResidual`) and the 3-D wing's
    (:class:`rompc_core.euler.residual3d.EulerResidual3D`)."""

    gamma: float

    @property
    def n_state(self) -> int: ...

    def residual(self, w: np.ndarray, xi: np.ndarray | None = None) -> np.ndarray: ...
    def freestream_state(self) -> np.ndarray: ...
    def to_vector(self, w: np.ndarray) -> np.ndarray: ...
    def to_field(self, vec: np.ndarray) -> np.ndarray: ...
    def mass_vector(self) -> np.ndarray: ...
    def local_time_step(self, w: np.ndarray) -> np.ndarray: ...
    def state_jacobian(self, w: np.ndarray, xi: np.ndarray | None = None) -> sp.csr_matrix: ...
    def fill_order(self) -> np.ndarray: ...


def _physical(problem: Discretisation, w: np.ndarray) -> bool:
    q = primitive(w, problem.gamma)
    return bool(np.all(q[0] > 0.0) and np.all(q[-1] > 0.0) and np.all(np.isfinite(q)))


class SteadySolver:
    """Newton/PTC steady solver that keeps its last Newton factorisation.

    Once the CFL number has reached ``cfl_newton`` the factorised matrix is the
    Jacobian itself (to 1e-8 relative), and it stays a good approximation at nearby
    states: the next solve from a nearby state (another angle of attack during trim,
    a small pitch step, a finer mesh level's injected solution is *not* nearby) first
    tries chord steps ``dw = -J_old^{-1} F(w)``, which cost one triangular solve
    instead of an assembly and a factorisation, and falls back to a fresh Newton
    step as soon as a chord step reduces the residual by less than ``chord_rate``.
    """

    def __init__(
        self,
        options: SteadyOptions | None = None,
        chord_rate: float = 0.25,
        cfl_newton: float = 1e8,
    ) -> None:
        self.options = options or SteadyOptions()
        self.chord_rate = chord_rate
        self.cfl_newton = cfl_newton
        self.lu: OrderedLU | None = None
        self._perm: np.ndarray | None = None
        self.factorisations = 0
        self.chord_steps = 0

    def adopt(self, lu: OrderedLU) -> None:
        """Use an existing factorisation of the Jacobian for chord steps."""
        self.lu = lu

    def solve(
        self, problem: Discretisation, w0: np.ndarray | None = None, xi: np.ndarray | None = None
    ) -> SteadyResult:
        """Converge ``F(w, xi, 0) = 0`` from ``w0`` (default: free stream).

        Raises :class:`SteadySolveError` naming the reached residual if
        ``steady.max_iter`` iterations do not reach ``steady.rel_tol``.
        """
        opts = self.options
        t0 = time.perf_counter()
        n = problem.n_state
        if self.lu is not None and self.lu.shape[0] != n:
            self.lu = None
        if self._perm is None or self._perm.size != n:
            self._perm = problem.fill_order()
        w = problem.freestream_state() if w0 is None else np.array(w0, dtype=float)
        ref = float(np.linalg.norm(problem.residual(problem.freestream_state(), xi)))
        if ref == 0.0:
            raise SteadySolveError("free-stream residual is zero: nothing to normalise by")
        mass = problem.mass_vector()
        res = problem.residual(w, xi)
        norm = float(np.linalg.norm(res))
        history = [norm / ref]
        cfl = opts.cfl_start if w0 is None else max(opts.cfl_start, opts.cfl_warm)
        for it in range(1, opts.max_iter + 1):
            if history[-1] <= opts.rel_tol:
                return SteadyResult(w, it - 1, history[-1], history, time.perf_counter() - t0)
            if self.lu is not None:
                w_new = w - problem.to_field(self.lu.solve(problem.to_vector(res)))
                if _physical(problem, w_new):
                    res_new = problem.residual(w_new, xi)
                    norm_new = float(np.linalg.norm(res_new))
                    if norm_new <= self.chord_rate * norm:
                        self.chord_steps += 1
                        w, res, norm = w_new, res_new, norm_new
                        history.append(norm / ref)
                        log.debug("chord  %2d  rel res %.3e", it, history[-1])
                        continue
                self.lu = None
                cfl = max(cfl, self.cfl_newton)
            jac = problem.state_jacobian(w, xi)
            dt = np.repeat(problem.local_time_step(w).reshape(-1), w.shape[0]) * cfl
            lu = OrderedLU(jac + sp.diags(mass / dt), self._perm)
            self.factorisations += 1
            dw = lu.solve(-problem.to_vector(res))
            step = 1.0
            while True:
                w_new = w + step * problem.to_field(dw)
                if _physical(problem, w_new):
                    res_new = problem.residual(w_new, xi)
                    norm_new = float(np.linalg.norm(res_new))
                    if np.isfinite(norm_new) and norm_new < 10.0 * norm:
                        break
                step *= 0.5
                cfl = max(opts.cfl_start, 0.25 * cfl)
                if step < 1e-3:
                    raise SteadySolveError(
                        f"steady solve: no admissible Newton step at iteration {it} "
                        f"(relative residual {history[-1]:.3e})"
                    )
            if step == 1.0 and cfl >= self.cfl_newton:
                self.lu = lu
            if step == 1.0:
                cfl = min(opts.cfl_max, cfl * max(0.1, norm / norm_new))
            w, res, norm = w_new, res_new, norm_new
            history.append(norm / ref)
            log.debug("newton %2d  rel res %.3e  cfl %.2e  step %.2f", it, history[-1], cfl, step)
        if history[-1] <= opts.rel_tol:
            return SteadyResult(w, opts.max_iter, history[-1], history, time.perf_counter() - t0)
        raise SteadySolveError(
            f"steady solve did not converge: relative residual {history[-1]:.3e} after "
            f"steady.max_iter = {opts.max_iter} iterations (steady.rel_tol = "
            f"{opts.rel_tol:.1e}); raise steady.max_iter or check the flow condition"
        )


def solve_steady(
    problem: Discretisation,
    w0: np.ndarray | None = None,
    xi: np.ndarray | None = None,
    options: SteadyOptions | None = None,
) -> SteadyResult:
    """One steady solve with a fresh :class:`SteadySolver`."""
    return SteadySolver(options).solve(problem, w0, xi)


def sequenced_solve(
    problem_on: Callable[[Mesh], EulerResidual],
    mesh: Mesh,
    solver: SteadySolver,
    from_level: int = 3,
) -> SteadyResult:
    """Steady solve from the free stream, with mesh sequencing on levels >= ``from_level``.

    The solution of the next coarser (nested) level, injected cell by cell, starts
    Newton much closer to the answer than the free stream, which saves most of the
    expensive factorisations on fine meshes.
    """
    w0 = None
    if mesh.spec.level >= from_level:
        coarse_mesh = build_mesh(coarser(mesh.spec))
        coarse = sequenced_solve(problem_on, coarse_mesh, SteadySolver(solver.options), from_level)
        w0 = prolong(coarse.w)
        log.info(
            "mesh sequencing: level %d solution injected on level %d",
            coarse_mesh.spec.level,
            mesh.spec.level,
        )
    return solver.solve(problem_on(mesh), w0)
