"""Fallback plans and the wave-off of the MPC (plain Python, no rclpy).

What happens when a QP of eq. (14) cannot be used (it failed, or, in the graph, overran
its time budget), shared by the reference simulator
(:func:`offline.control.simulator.simulate`) and the MPC node
(:class:`uav_rompc.loops.MPCLoop`), so both take the same decisions with the same
floating-point operations (docs/graph.md, "Faults: lost measurements, solver failure,
wave-off").

Modes (the ``mode`` block of the ``nominal_input`` message):

* :data:`NOMINAL` (0): the QP's plan.
* :data:`FALLBACK` (1): the previous plan shifted by one MPC step and completed by the
  terminal law ``u = K_t x_N`` (``planner.shifted_plan``): the candidate of the
  recursive-feasibility argument, inside the tightened sets when the previous plan
  was (X_f is invariant under ``K_t``).
* :data:`WAVEOFF` (2): the approach is abandoned for good (latched): the nominal input
  follows the climb-out law of :class:`WaveOff` instead of any plan.

The wave-off starts when the first QP fails (there is no plan to shift: the nominal
state lies outside the feasible set, the precondition of the guarantee), when the
shifted plan itself is not inside the tightened sets (the planned trajectory is
infeasible), or when ``max_fallbacks`` fallback plans in a row were flown and the QP
fails once more.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

NOMINAL, FALLBACK, WAVEOFF = 0, 1, 2
MODE_NAMES = {NOMINAL: "nominal", FALLBACK: "fallback", WAVEOFF: "waveoff"}
# rigid-body states of the ROM (offline.fom.RIGID_STATES): dp_x, dp_z, dtheta, dp_x_dot, ...
I_PX, I_PZ, I_VX, I_VZ = 0, 1, 3, 4
DEFAULT_CLIMB_RATE = 2.0  # m/s relative to the glideslope, inside the tightened |dp_z_dot|
DEFAULT_MAX_FALLBACKS = 10  # 0.5 s of shifted plans before a further failure waves off


class NoPlan(RuntimeError):
    """The QP failed with no earlier plan to shift and no wave-off to fly."""


def input_box(hu: np.ndarray, hu_rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lower, upper)`` of the input set ``hu u <= hu_rhs`` when it is a box (else ValueError)."""
    hu, rhs = np.asarray(hu, dtype=float), np.asarray(hu_rhs, dtype=float)
    m = hu.shape[1]
    lo, hi = np.full(m, -np.inf), np.full(m, np.inf)
    for row, b in zip(hu, rhs, strict=True):
        nz = np.flatnonzero(row)
        if nz.size != 1:
            raise ValueError(f"wave-off: the input set must be a box, got the row {row}")
        i, a = int(nz[0]), float(row[nz[0]])
        if a > 0:
            hi[i] = min(hi[i], b / a)
        else:
            lo[i] = max(lo[i], b / a)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise ValueError(f"wave-off: the input box must be bounded, got {lo} .. {hi}")
    return lo, hi


class WaveOff:
    """The climb-out law: ``u_bar_j = clip_U(u_c + K_t (x_bar_j - x_ref_j))`` on the MPC grid.

    ``x_ref_j`` is the steady climb of the nominal ROM at ``climb_rate`` (m/s, up,
    relative to the glideslope; ``dp_x_dot = 0``) through the position ``x_bar`` had
    when the wave-off began: with the MPC model ``x+ = A x + B u`` (0.05 s, eq. 13),
    ``(x_c, u_c)`` solves ``A x_c + B u_c = x_c + climb_rate T e_{dp_z}`` (the positions
    are integrators, so their columns of ``A - I`` vanish and the remaining ``n``
    unknowns are fixed); ``x_ref_j = x_c + [p_x0, p_z0 + climb_rate T j, 0, ...]``.
    ``A + B K_t`` is stable (the terminal law), so ``x_bar`` converges to the climb; the
    clip keeps ``u_bar`` inside the *tightened* input box ``U_bar`` of the QP. The
    error dynamics (eq. 17) do not depend on ``u_bar``, so the applied
    ``u = u_bar + K (x_hat - x_bar)`` stays inside the original input box as long as
    the tube bounds hold (docs/graph.md has the argument and its limits).
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        K_t: np.ndarray,
        hu: np.ndarray,
        hu_rhs: np.ndarray,
        dt: float,
        climb_rate: float = DEFAULT_CLIMB_RATE,
    ) -> None:
        A, B, K_t = (np.asarray(a, dtype=float) for a in (A, B, K_t))
        n, m = B.shape
        if not np.isfinite(climb_rate):
            raise ValueError(f"wave-off: climb_rate must be a finite number, got {climb_rate}")
        if not np.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"wave-off: dt must be a positive number of seconds, got {dt}")
        a_i = A - np.eye(n)
        if np.any(a_i[:, [I_PX, I_PZ]] != 0.0):
            raise ValueError("wave-off: the positions dp_x, dp_z must be integrators of the model")
        self.n, self.m = n, m
        self.A, self.B, self.K_t = A, B, K_t
        self.lo, self.hi = input_box(hu, hu_rhs)
        self.climb_rate, self.dt = float(climb_rate), float(dt)
        free = [i for i in range(n) if i not in (I_PX, I_PZ)]
        rhs = np.zeros(n)
        rhs[I_PZ] = self.climb_rate * self.dt
        sol = np.linalg.solve(np.hstack([a_i[:, free], B]), rhs)
        self.x_c = np.zeros(n)
        self.x_c[free] = sol[: n - 2]
        self.u_c = sol[n - 2 :]
        if np.any(self.u_c < self.lo) or np.any(self.u_c > self.hi):
            raise ValueError(
                f"wave-off: the climb at {climb_rate} m/s needs u_c = {self.u_c}, outside the "
                f"tightened input box {self.lo} .. {self.hi}"
            )
        self.p0: np.ndarray | None = None  # positions at the start of the wave-off
        self.j = 0  # MPC steps since the start

    @classmethod
    def from_planner(
        cls, planner: Any, dt: float, climb_rate: float = DEFAULT_CLIMB_RATE
    ) -> WaveOff:
        """From an ``offline.control.mpc.ROMPC`` (its MPCData: A, B, K_t, hu, hu_rhs) whose
        model steps ``dt`` seconds (the MPC period)."""
        d = planner.data
        if d.K_t is None:
            raise ValueError("wave-off: the planner has no terminal law K_t")
        return cls(d.A, d.B, d.K_t, d.hu, d.hu_rhs, dt, climb_rate)

    @property
    def started(self) -> bool:
        return self.p0 is not None

    def reference(self, j: int) -> np.ndarray:
        """``x_ref`` ``j`` MPC steps after the start."""
        ref = self.x_c.copy()
        ref[I_PX] += self.p0[0]
        ref[I_PZ] += self.p0[1] + self.climb_rate * self.dt * j
        return ref

    def law(self, xbar: np.ndarray, j: int) -> np.ndarray:
        """``u_bar`` at step ``j`` from ``x_bar`` (no state change)."""
        return np.clip(self.u_c + self.K_t @ (xbar - self.reference(j)), self.lo, self.hi)

    def next_input(
        self, xbar: np.ndarray, horizon: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u_bar, x_plan (N+1, n), u_plan (N, m))`` of the next MPC step; starts the
        wave-off on the first call. The plan is the law flown forward on the 0.05 s model
        (for the record; the nominal ROM itself is stepped by the caller)."""
        xbar = np.asarray(xbar, dtype=float)
        if self.p0 is None:
            self.p0 = xbar[[I_PX, I_PZ]].copy()
        x_plan = np.empty((horizon + 1, self.n))
        u_plan = np.empty((horizon, self.m))
        x_plan[0] = xbar
        for i in range(horizon):
            u_plan[i] = self.law(x_plan[i], self.j + i)
            x_plan[i + 1] = self.A @ x_plan[i] + self.B @ u_plan[i]
        self.j += 1
        return u_plan[0].copy(), x_plan, u_plan


@dataclass
class Decision:
    """What the MPC flies for one grid step."""

    u0: np.ndarray
    u_plan: np.ndarray
    x_plan: np.ndarray
    ok: bool  # the solver's verdict (False also in wave-off: no QP was used)
    mode: int
    status: str


class PlanSupervisor:
    """Fallback and wave-off decisions (module docstring), one grid step at a time.

    ``shift(sol)``: the previous ok solution shifted by one step (``planner.shifted_plan``).
    ``waveoff``: None keeps the behaviour without a wave-off (every failure flies the
    shifted plan, a failure of the first QP raises :class:`NoPlan`).
    """

    def __init__(
        self,
        shift: Callable[[Any], Any],
        horizon: int,
        waveoff: WaveOff | None = None,
        max_fallbacks: int = DEFAULT_MAX_FALLBACKS,
    ) -> None:
        if (
            isinstance(max_fallbacks, bool)
            or int(max_fallbacks) != max_fallbacks
            or max_fallbacks < 0
        ):
            raise ValueError(f"max_fallbacks must be an integer >= 0, got {max_fallbacks!r}")
        self.shift = shift
        self.horizon = int(horizon)
        self.waveoff = waveoff
        self.max_fallbacks = int(max_fallbacks)
        self.failures = 0  # QPs not used (failed or over budget)
        self.fallbacks = 0  # shifted plans flown
        self.consecutive = 0  # fallbacks in a row
        self.waveoff_step: int | None = None  # grid substep where the wave-off began
        self.waveoff_reason = ""
        self._last_ok = None

    @property
    def mode(self) -> int:
        if self.waveoff_step is not None:
            return WAVEOFF
        return FALLBACK if self.consecutive else NOMINAL

    @property
    def waved_off(self) -> bool:
        return self.waveoff_step is not None

    def decide(
        self, k: int, xbar: np.ndarray, sol: Any = None, failed: str | None = None
    ) -> Decision:
        """The decision at grid substep ``k``: ``sol`` the QP's solution (None once waved
        off), ``failed`` why it cannot be used (None: it is ok)."""
        if self.waved_off:
            return self._waveoff(k, xbar, "")
        status = str(getattr(sol, "status", ""))
        if failed is None:
            self._last_ok = sol
            self.consecutive = 0
            return Decision(sol.u0, sol.u_plan, sol.x_plan, True, NOMINAL, status)
        self.failures += 1
        if self._last_ok is None:
            if self.waveoff is None:
                raise NoPlan(failed)
            return self._waveoff(k, xbar, f"first QP failed ({failed})")
        if self.waveoff is not None and self.consecutive >= self.max_fallbacks:
            return self._waveoff(
                k, xbar, f"{self.consecutive} fallback plans in a row, then {failed}"
            )
        shifted = self.shift(self._last_ok)
        if self.waveoff is not None and not bool(getattr(shifted, "ok", True)):
            why = f"{failed}; the shifted plan is infeasible ({shifted.status})"
            return self._waveoff(k, xbar, why)
        self._last_ok = shifted
        self.fallbacks += 1
        self.consecutive += 1
        return Decision(
            shifted.u0,
            shifted.u_plan,
            shifted.x_plan,
            False,
            FALLBACK,
            f"failed ({failed}); using {shifted.status}",
        )

    def _waveoff(self, k: int, xbar: np.ndarray, why: str) -> Decision:
        if self.waveoff_step is None:
            self.waveoff_step, self.waveoff_reason = k, why
        u0, x_plan, u_plan = self.waveoff.next_input(xbar, self.horizon)
        status = f"wave-off since substep {self.waveoff_step} ({self.waveoff_reason})"
        return Decision(u0, u_plan, x_plan, False, WAVEOFF, status)
