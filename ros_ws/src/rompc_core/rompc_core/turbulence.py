"""Dryden turbulence, MIL-F-8785C low altitude (h < 1000 ft), as exactly sampled processes.

Spectra (one-sided, per rad/s, frozen field ``omega = Omega V``; MIL-F-8785C 3.7.2.1
and MIL-HDBK-1797 Appendix A; the Modelica Standard Library's
``Blocks.Examples.NoiseExamples.DrydenContinuousTurbulence`` quotes ``Phi_w``):

    Phi_u(omega) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u omega / V)^2)
    Phi_w(omega) = sigma_w^2 (L_w / (pi V)) (1 + 3 (L_w omega / V)^2) / (1 + (L_w omega / V)^2)^2

each integrating to ``sigma^2``.  Low-altitude parameters, ``h`` and ``L`` in ft::

    L_w = h,   L_u = h / (0.177 + 0.000823 h)^1.2,
    sigma_w = 0.1 W20,   sigma_u = sigma_w / (0.177 + 0.000823 h)^0.4

with ``W20`` the wind speed at 20 ft: light 15 kt, moderate 30 kt, severe 45 kt.

Sampling.  Each component is the output of its shaping filter ``H(s)`` (``H_u =
K / (1 + tau s)``, ``H_w = K (1 + sqrt 3 tau s) / (1 + tau s)^2``, ``tau = L / V``)
driven by white noise, in state space ``x' = A x + B n``, ``y = C x``.  The filter is
discretised exactly (Van Loan): ``x_{k+1} = Phi x_k + chol(Q_d) n_k`` with ``Q_d`` the
covariance the white noise adds over one step, so the samples have exactly the
continuous process's covariance at the sample times (their spectrum is the aliased
``Phi``; no Euler-discretisation error).  The recursion runs as one ``lfilter`` per
noise input; the first ``20 tau_max`` s are a burn-in that is thrown away, which starts
the output stationary to ``exp(-20)``.  Seeded: one ``numpy`` Generator per series.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig

FT = 0.3048  # m
KNOT = 1852.0 / 3600.0  # m/s
W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}  # MIL-F-8785C 3.7.2.1


@dataclass(frozen=True)
class DrydenParameters:
    """``sigma`` (m/s) and ``L`` (m) of the longitudinal (u) and vertical (w) components."""

    sigma_u: float
    sigma_w: float
    length_u: float
    length_w: float

    @classmethod
    def low_altitude(cls, altitude_m: float, w20_mps: float) -> DrydenParameters:
        """MIL-F-8785C low-altitude formulas (module docstring) at ``altitude_m`` (10 ft to
        1000 ft) for the wind ``w20_mps`` at 20 ft."""
        h_ft = altitude_m / FT
        if not np.isfinite(h_ft) or not 10.0 <= h_ft <= 1000.0:
            raise ValueError(
                f"turbulence.altitude_m must be between 10 ft and 1000 ft (3.05 m to 304.8 m) "
                f"for the low-altitude model, got {altitude_m}"
            )
        if not np.isfinite(w20_mps) or w20_mps < 0.0:
            raise ValueError(f"turbulence.w20 must be a wind speed >= 0 m/s, got {w20_mps}")
        base = 0.177 + 0.000823 * h_ft
        sigma_w = 0.1 * w20_mps
        return cls(
            sigma_u=sigma_w / base**0.4,
            sigma_w=sigma_w,
            length_u=h_ft / base**1.2 * FT,
            length_w=h_ft * FT,
        )


def white_noise_intensity(params: DrydenParameters, v: float) -> np.ndarray:
    """``(W_u, W_w)`` (m^2/s): the intensity of the white noise whose spectrum equals the
    Dryden spectra at zero frequency, ``pi Phi(0)``, i.e. the integral of each
    component's autocovariance: ``2 sigma_u^2 L_u / V`` and ``sigma_w^2 L_w / V``
    (the vertical autocovariance ``sigma^2 (1 - V|t|/(2L)) exp(-V|t|/L)`` integrates to
    half the longitudinal one's). A Kalman design takes the gust as process noise of
    this intensity (:mod:`offline.synthesis.gains`)."""
    if not (np.isfinite(v) and v > 0.0):
        raise ValueError(f"turbulence: the airspeed must be positive, got {v}")
    return np.array(
        [2.0 * params.sigma_u**2 * params.length_u / v, params.sigma_w**2 * params.length_w / v]
    )


def dryden_psd(component: str, omega: np.ndarray, sigma: float, length: float, v: float):
    """One-sided ``Phi_u`` or ``Phi_w`` (m^2/s^2 per rad/s) of the module docstring."""
    x = length * np.asarray(omega, dtype=float) / v
    if component == "u":
        return sigma**2 * (2.0 * length / (np.pi * v)) / (1.0 + x**2)
    if component == "w":
        return sigma**2 * (length / (np.pi * v)) * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2
    raise ValueError(f"Dryden component must be 'u' or 'w', got {component!r}")


def shaping_filter(component: str, sigma: float, length: float, v: float):
    """``(A, B, C)`` of the shaping filter whose output, driven by unit white noise
    (``E n(t) n(s) = delta(t - s)``), has variance ``sigma^2`` and spectrum
    :func:`dryden_psd` (one-sided ``Phi = |H|^2 / pi``)."""
    tau = length / v
    if component == "u":
        k = sigma * np.sqrt(2.0 * tau)  # variance K^2 / (2 tau)
        return np.array([[-1.0 / tau]]), np.array([[1.0]]), np.array([[k / tau]])
    if component == "w":
        # K (1 + sqrt3 tau s) / (1 + tau s)^2 = K/tau^2 (1 + sqrt3 tau s) / (s + 1/tau)^2
        a = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
        b = np.array([[0.0], [1.0]])
        k = sigma * np.sqrt(tau)  # variance K^2 (1 + 3) / (4 tau) = K^2 / tau
        c = (k / tau**2) * np.array([[1.0, np.sqrt(3.0) * tau]])
        return a, b, c
    raise ValueError(f"Dryden component must be 'u' or 'w', got {component!r}")


def exact_discretisation(a: np.ndarray, b: np.ndarray, h: float):
    """``(Phi, Q_d)``: ``e^{A h}`` and ``int_0^h e^{A s} B B^T e^{A^T s} ds`` (Van Loan)."""
    n = a.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -a
    big[:n, n:] = b @ b.T
    big[n:, n:] = a.T
    e = sla.expm(big * h)
    phi = e[n:, n:].T
    return phi, phi @ e[:n, n:]


def sampled_process(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, h: float, count: int, rng: np.random.Generator
) -> np.ndarray:
    """``count`` exact samples at step ``h`` of the stationary output ``y = C x`` of
    ``x' = A x + B n`` (module docstring: exact discretisation, burn-in, lfilter)."""
    phi, q = exact_discretisation(a, b, h)
    q = 0.5 * (q + q.T)
    lower = np.linalg.cholesky(q)
    slowest = 1.0 / np.min(np.abs(np.linalg.eigvals(a).real))
    burn = int(np.ceil(20.0 * slowest / h))
    n = a.shape[0]
    noise = rng.standard_normal((burn + count, n))
    out = np.zeros(burn + count)
    for j in range(n):  # x_{k+1} = Phi x_k + L n_k, y_k = C x_k: one filter per input
        num, den = sig.ss2tf(phi, lower[:, j : j + 1], c, np.zeros((1, 1)))
        out += sig.lfilter(num[0], den, noise[:, j])
    return out[burn:]


@dataclass(frozen=True)
class DrydenTurbulence:
    """Seeded longitudinal and vertical gust series (m/s) at step ``dt`` for airspeed ``v``."""

    params: DrydenParameters
    airspeed: float
    dt: float = 0.01

    def __post_init__(self) -> None:
        if not np.isfinite(self.airspeed) or self.airspeed <= 0.0:
            raise ValueError(f"turbulence.airspeed must be > 0 m/s, got {self.airspeed}")
        if not np.isfinite(self.dt) or self.dt <= 0.0:
            raise ValueError(f"turbulence.dt must be > 0 s, got {self.dt}")

    def series(self, count: int, seed: int | np.random.Generator) -> np.ndarray:
        """``(count, 2)``: ``[u_g, w_g]`` (along the flight path, up) from ``seed`` (the u
        and w components from the two streams of ``default_rng(seed).spawn(2)``)."""
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        rng_u, rng_w = rng.spawn(2)
        p, v = self.params, self.airspeed
        out = np.zeros((int(count), 2))
        for col, (comp, sigma, length, r) in enumerate(
            (("u", p.sigma_u, p.length_u, rng_u), ("w", p.sigma_w, p.length_w, rng_w))
        ):
            if sigma > 0.0:
                out[:, col] = sampled_process(*shaping_filter(comp, sigma, length, v), self.dt,
                                              int(count), r)  # fmt: skip
        return out
