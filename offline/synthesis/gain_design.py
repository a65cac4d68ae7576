"""Gains K and L designed to shrink the constraint tightening (paper V.B-C, its "future
work"; issue 17; derivation in docs/synthesis.md §7).

The paper notes that its tightening is "more of a result of the choice of the
controller gains K than it is due to model reduction error". Here K and L are chosen to
minimise the weighted sum of the normalised error bounds of Table 1,

    J(K, L) = sum_i Delta_i(K, L) / b_i,    Delta_i = omega part + r part   (§3),

with no row more than ``max_row_increase`` above its LQR value, and with the
implemented closed loop (the full-size plant, estimator and control law at the 0.01 s
substep) stable.

**Parameters.** ``theta`` in R^21 maps to (K, L) through the designs of
:mod:`offline.synthesis.gains`: log multipliers on the six rigid-body LQR weights, the
fluid weight, the two input weights, the three disturbance and six noise levels of the
Kalman weights and its regularisation, plus two stability shifts (K from the LQR of
``A + alpha_K I``, L from the dual LQR of ``A + alpha_L I``, in 1/s). ``theta = 0`` is
the LQR design. This keeps K and L stabilising for the ROM by construction, and the
search is 21-dimensional instead of the 208 entries of K and L.

**The model the search minimises.** For fixed multipliers the omega part is a closed
form of the closed loop's impulse responses. The r part of output o at substep offset
s is an LP, ``max c_{o,s}(K, L) . r`` over admissible nominal sequences. Its feasible set
does not depend on the gains, so every maximiser ``X`` found at earlier gains is
feasible, and

    r_{o,s}(K, L) >= max_X |c_{o,s}(K, L) . X|

(the set is symmetric). This "bundle" lower model is exact at every point where the LPs
were solved. Powell's method minimises the model within a trust region around the
current point. The exact bound (40 LPs) then decides: the step is taken only if J
decreases. The trust radius grows after a good prediction and shrinks after a poor one.
A dual (upper) model with fixed multipliers was tried first: it has a kink at the point
where it is exact and Powell could not leave LQR (measured on the default model).

**Speed.** The model needs the impulse responses at each trial point. Here the fluid
kernel (582 lags) is replaced by its eigensystem realisation (ERA) of order ``r``, with
the Hankel tail below 1e-12, and the loop after the first MPC step becomes one
autonomous linear map. This is a second evaluation of the loop of
:func:`offline.synthesis.tightening.closed_loop_responses`, kept for speed: measured
0.08 s per trial, against 0.8 s for the realisation stepped through that function and
3.7 s for the kernel itself. It is tested against that function to round-off. Every
exact evaluation, and the final tightening, uses the kernel itself.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize as so

from offline.rom import ReducedOrderModel
from offline.synthesis.gains import estimator_gain, lqr, state_weight
from offline.synthesis.tightening import (
    OUTPUT_NAMES,
    KernelStepper,
    bounds_from_responses,
    closed_loop_responses,
    estimator_zoh,
    omega_bound,
)
from rompc_core.fluid_kernel import FluidKernel
from rompc_core.systems import zoh
from rompc_core.vehicle import INPUTS, N_RIGID, RIGID_STATES

log = logging.getLogger(__name__)

# the two stability shifts, in 1/s per unit of theta
SHIFT_SCALE = 0.1
# the penalty on a row above (1 + max_row_increase) of its LQR value, per unit of ratio
ROW_PENALTY = 10.0


class GainDesignError(RuntimeError):
    """The optimised design found no admissible gains that lower the tightening."""


def parameter_names() -> tuple[str, ...]:
    """The 21 entries of ``theta`` (module docstring)."""
    return (
        *(f"log_q_{n}" for n in RIGID_STATES),
        "log_q_fluid",
        *(f"log_r_{n}" for n in INPUTS),
        "log_d_x",
        "log_d_z",
        "log_d_theta",
        *(f"log_v_{n}" for n in RIGID_STATES),
        "log_kalman_eps",
        "alpha_K",
        "alpha_L",
    )


@dataclass(frozen=True)
class WeightMap:
    """``theta -> (K, L)`` around the LQR design of :mod:`offline.synthesis.gains`."""

    rom: ReducedOrderModel
    q_rigid: np.ndarray
    q_fluid: float
    r_input: np.ndarray  # (m,) diagonal
    d_max: np.ndarray
    v_max: np.ndarray
    eps: float = 1e-6
    gust_noise: np.ndarray | None = None  # the wind's process weight of L (gains module)

    @property
    def size(self) -> int:
        return len(parameter_names())

    def gains(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = np.asarray(theta, dtype=float)
        if th.shape != (self.size,) or not np.all(np.isfinite(th)):
            raise ValueError(f"theta must be {self.size} finite numbers")
        e = np.exp
        q = state_weight(self.rom, np.asarray(self.q_rigid) * e(th[:6]), self.q_fluid * e(th[6]))
        r = np.diag(np.asarray(self.r_input) * e(th[7:9]))
        ar, n = self.rom.Ar, self.rom.n
        k, _ = lqr(ar + SHIFT_SCALE * th[19] * np.eye(n), self.rom.Br, q, r)
        lgain = estimator_gain(
            ar + SHIFT_SCALE * th[20] * np.eye(n),
            self.rom.Cr,
            self.rom.Bdr,
            np.asarray(self.d_max) * e(th[9:12]),
            np.asarray(self.v_max) * e(th[12:18]),
            eps=self.eps * e(th[18]),
            gust_noise=self.gust_noise,
        )
        return k, lgain


@dataclass(frozen=True)
class KernelRealisation:
    """ERA of the fluid kernel: ``F_l ~ C A^l B`` (module docstring, "Speed")."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    kernel_error: float  # max |F_l - C A^l B| / max |F_l| over the kernel's lags

    @classmethod
    def of(cls, kernel: FluidKernel, tail: float = 1e-12) -> KernelRealisation:
        f = kernel.f
        lags, p, q = f.shape
        half = lags // 2 + 1
        pad = np.concatenate([f, np.zeros((2 * half + 1 - lags, p, q))])
        hankel = np.block([[pad[i + j] for j in range(half)] for i in range(half)])
        shifted = np.block([[pad[i + j + 1] for j in range(half)] for i in range(half)])
        u, s, vt = np.linalg.svd(hankel)
        rest = np.cumsum(s[::-1])[::-1]  # rest[r] = sum_{i >= r} s_i
        order = int(np.argmax(rest <= tail * s[0])) if np.any(rest <= tail * s[0]) else s.size
        sq = np.sqrt(s[:order])
        a = (u[:, :order].T @ shifted @ vt[:order].T) / sq[:, None] / sq[None, :]
        b = (sq[:, None] * vt[:order])[:, :q]
        c = (u[:, :order] * sq)[:p]
        err, term = 0.0, b.copy()
        for lag in range(lags):
            err = max(err, float(np.max(np.abs(c @ term - f[lag]))))
            term = a @ term
        return cls(A=a, B=b, C=c, kernel_error=err / float(np.max(np.abs(f))))


@dataclass(frozen=True)
class LoopModel:
    """Impulse responses of the implemented closed loop with the realised kernel: the
    r-part coefficients in the LPs' time order and the omega part (module docstring)."""

    kernel: FluidKernel
    realisation: KernelRealisation
    rom: ReducedOrderModel
    w_box: np.ndarray  # (d, v) box
    h: float
    substeps: int
    tau: int
    tau_omega: int

    def responses(
        self, k_gain: np.ndarray, lgain: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """``(coeff (outputs, substeps, tau (n + m)), omega part (outputs,), spectral
        radius of the loop's substep map)``; the same loop as ``closed_loop_responses``."""
        kern, ra, rom = self.kernel, self.realisation, self.rom
        n, m = rom.Br.shape
        nd, ny, p = kern.hbw1.shape[1], N_RIGID, N_RIGID + m
        sub, steps = self.substeps, self.substeps * self.tau_omega
        sig = np.linalg.inv(kern.sigma)
        e11, hb1, hbw1, ck = sig @ kern.e11, sig @ kern.hb1, sig @ kern.hbw1, sig @ ra.C
        phi_e, gam_u, gam_y = estimator_zoh(rom.Ar, rom.Br, rom.Cr, lgain, self.h)
        phi_h, gam_h = zoh(rom.Ar, rom.Br, self.h)
        nr = ra.A.shape[0]
        cols = n + m + nd + ny
        q = np.zeros((N_RIGID, cols))
        s = np.zeros((nr, cols))
        xhat = np.zeros((n, cols))
        xbar = np.zeros((n, cols))
        xbar[:, :n] = np.eye(n)
        ubar = np.zeros((m, cols))
        ubar[:, n : n + m] = np.eye(m)
        d0 = np.zeros((nd, cols))
        d0[:, n + m : n + m + nd] = np.eye(nd)
        v0 = np.zeros((ny, cols))
        v0[:, n + m + nd :] = np.eye(ny)
        out = np.empty((steps, p, cols))
        for k in range(sub):  # the first MPC step: the nominal moves, omega enters at k = 0
            kd = k_gain @ (xhat - xbar)
            out[k, :N_RIGID], out[k, N_RIGID:] = q - xbar[:N_RIGID], kd
            u = ubar + kd
            y = q + v0 if k == 0 else q
            if k > 0:
                s = ra.A @ s + ra.B @ q
            q = e11 @ q + hb1 @ u + ck @ s + (hbw1 @ d0 if k == 0 else 0.0)
            xhat = phi_e @ xhat + gam_u @ u + gam_y @ y
            xbar = phi_h @ xbar + gam_h @ ubar
        # then autonomous: z = (q, s, x_hat), z_{k+1} = M z_k, outputs [q; K x_hat]
        nz = N_RIGID + nr + n
        big = np.zeros((nz, nz))
        i_s, i_x = slice(N_RIGID, N_RIGID + nr), slice(N_RIGID + nr, nz)
        big[:N_RIGID, :N_RIGID] = e11 + ck @ ra.B
        big[:N_RIGID, i_s] = ck @ ra.A
        big[:N_RIGID, i_x] = hb1 @ k_gain
        big[i_s, :N_RIGID], big[i_s, i_s] = ra.B, ra.A
        big[i_x, :N_RIGID], big[i_x, i_x] = gam_y, phi_e + gam_u @ k_gain
        radius = float(np.max(np.abs(np.linalg.eigvals(big))))
        c_out = np.zeros((p, nz))
        c_out[:N_RIGID, :N_RIGID] = np.eye(N_RIGID)
        c_out[N_RIGID:, i_x] = k_gain
        rows = [c_out]
        for _ in range(sub - 1):
            rows.append(rows[-1] @ big)
        block = np.vstack(rows)
        step = np.linalg.matrix_power(big, sub)
        z = np.vstack([q, s, xhat])
        for j in range(1, steps // sub):
            out[j * sub : (j + 1) * sub] = (block @ z).reshape(sub, p, cols)
            z = step @ z
        end = sub * self.tau
        c_r = out[:end, :, : n + m].reshape(self.tau, sub, p, n + m)[::-1]
        coeff = np.ascontiguousarray(c_r.transpose(2, 1, 0, 3)).reshape(p, sub, -1)
        return coeff, omega_bound(out[:, :, n + m :], self.w_box), radius


@dataclass
class GainDesign:
    """The result: gains, the bounds they give and the search's history."""

    K: np.ndarray
    L: np.ndarray
    theta: np.ndarray
    bound: np.ndarray  # (outputs,) omega + r part at the optimum (exact LPs)
    bound_lqr: np.ndarray  # (outputs,) the same for the LQR design
    objective: float
    objective_lqr: float
    history: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    model_evaluations: int = 0
    realisation_order: int = 0
    realisation_error: float = 0.0


def objective(bound: np.ndarray, original: np.ndarray, weights: np.ndarray) -> float:
    """``sum_i w_i Delta_i / b_i`` (module docstring)."""
    return float(np.sum(weights * bound / original))


def optimise_gains(
    weights_map: WeightMap,
    kernel: FluidKernel,
    ad: np.ndarray,
    bd: np.ndarray,
    original: np.ndarray,
    head_box: np.ndarray,
    u_box: np.ndarray,
    w_box: np.ndarray,
    dt: float,
    substeps: int,
    tau: int,
    *,
    iterations: int = 6,
    trust_radius: float = 1.0,
    max_row_increase: float = 0.05,
    evaluations: int = 300,
    intersample: bool = True,
    lp_solver: str = "banded",
    workers: int = 2,
    row_weights: np.ndarray | None = None,
    progress=None,
) -> GainDesign:
    """The trust-region search of the module docstring, from the LQR design.

    Raises :class:`GainDesignError` when the LQR loop is unstable or no step lowers
    the objective with every row within ``max_row_increase`` of LQR's."""
    t0 = time.perf_counter()
    h = dt / substeps
    rom = weights_map.rom
    p = N_RIGID + rom.Br.shape[1]
    w = np.ones(p) if row_weights is None else np.asarray(row_weights, dtype=float)
    real = KernelRealisation.of(kernel)
    model = LoopModel(kernel, real, rom, w_box, h, substeps, tau, 2 * tau)
    log.info(
        "gain design: kernel realised at order %d (error %.1e)",
        real.A.shape[0],
        real.kernel_error,
    )

    def exact(k_gain, lgain):
        resp = closed_loop_responses(
            KernelStepper(kernel), rom.Ar, rom.Br, rom.Cr, k_gain, lgain, h, substeps, tau,
            steps=substeps * 2 * tau,
        )  # fmt: skip
        res = bounds_from_responses(
            resp, np.arange(p), ad, bd, original, head_box, u_box, w_box, substeps, tau,
            names=OUTPUT_NAMES, lp_solver=lp_solver, workers=workers,
            intersample=intersample, keep_maximisers=True,
        )  # fmt: skip
        x = res.maximisers.reshape(p, res.maximisers.shape[1], -1)
        return res.omega_part + res.r_part, x

    theta = np.zeros(weights_map.size)
    k0, l0 = weights_map.gains(theta)
    _, _, radius0 = model.responses(k0, l0)
    if radius0 >= 1.0:
        raise GainDesignError(f"the LQR loop is unstable (spectral radius {radius0:.6f})")
    bound_lqr, x0 = exact(k0, l0)
    bundle = [x0]
    cap = (1.0 + max_row_increase) * bound_lqr

    def penalised(bound: np.ndarray) -> float:
        over = np.maximum(0.0, bound / bound_lqr - (1.0 + max_row_increase))
        return objective(bound, original, w) + ROW_PENALTY * float(over.sum())

    offsets = substeps if intersample else 1
    count = {"n": 0}

    def model_value(th: np.ndarray) -> float:
        count["n"] += 1
        try:
            k_gain, lgain = weights_map.gains(th)
            coeff, omega, radius = model.responses(k_gain, lgain)
        except (np.linalg.LinAlgError, ValueError):
            return np.inf
        if radius >= 1.0 or not np.all(np.isfinite(coeff)):
            return np.inf
        r_part = np.zeros(p)
        for x in bundle:
            r_part = np.maximum(
                r_part, np.abs(np.einsum("osj,osj->os", coeff[:, :offsets], x)).max(axis=1)
            )
        return penalised(omega + r_part)

    current, best = penalised(bound_lqr), (theta, bound_lqr, k0, l0)
    j_lqr = objective(bound_lqr, original, w)
    history = [{"iteration": 0, "objective": j_lqr, "radius": trust_radius, "accepted": True}]
    log.info("gain design: LQR objective %.4f (sum of normalised bounds)", j_lqr)
    rho = trust_radius
    for it in range(1, iterations + 1):
        bounds = [(c - rho, c + rho) for c in theta]
        res = so.minimize(
            model_value, theta, method="Powell", bounds=bounds,
            options={"maxfev": evaluations, "xtol": 1e-3, "ftol": 1e-5},
        )  # fmt: skip
        predicted = float(res.fun)
        if not np.isfinite(predicted) or predicted >= current - 1e-9:
            history.append({"iteration": it, "radius": rho, "predicted": predicted,
                            "accepted": False, "reason": "model: no descent"})  # fmt: skip
            rho *= 0.5
            if progress is not None:
                progress(it, iterations)
            continue
        k_gain, lgain = weights_map.gains(res.x)
        bound, x = exact(k_gain, lgain)
        bundle.append(x)
        actual = penalised(bound)
        ratio = (current - actual) / max(current - predicted, 1e-12)
        accepted = actual < current
        history.append({
            "iteration": it, "radius": rho, "predicted": predicted, "actual": actual,
            "objective": objective(bound, original, w), "ratio": ratio, "accepted": accepted,
            "max_row_ratio": float(np.max(bound / bound_lqr)),
        })  # fmt: skip
        log.info(
            "gain design: iteration %d radius %.2f: model %.4f, exact %.4f (%s)",
            it, rho, predicted, actual, "taken" if accepted else "refused",
        )  # fmt: skip
        if accepted:
            theta, current = res.x, actual
            if np.all(bound <= cap * (1.0 + 1e-12)):
                best = (theta, bound, k_gain, lgain)
        rho = rho * 2.0 if accepted and ratio > 0.75 else rho * 0.5 if ratio < 0.25 else rho
        if progress is not None:
            progress(it, iterations)
    theta_b, bound_b, k_b, l_b = best
    if best[1] is bound_lqr:
        raise GainDesignError(
            "the optimised gain design found no gains that lower the tightening with every "
            f"row within {100 * max_row_increase:.0f} % of LQR's ({iterations} iterations)"
        )
    return GainDesign(
        K=k_b,
        L=l_b,
        theta=theta_b,
        bound=bound_b,
        bound_lqr=bound_lqr,
        objective=objective(bound_b, original, w),
        objective_lqr=j_lqr,
        history=history,
        seconds=time.perf_counter() - t0,
        model_evaluations=count["n"],
        realisation_order=int(real.A.shape[0]),
        realisation_error=real.kernel_error,
    )
