"""Fallback plans and the wave-off of the MPC (plain Python, no rclpy).

What happens when a QP of eq. (14) cannot be used (it failed, or, in the graph, overran
its time budget), shared by the reference simulator
(:func:`rompc_core.simulator.simulate`) and the MPC node
(:class:`rompc_core.loops.MPCLoop`), so both take the same decisions with the same
floating-point operations (docs/graph.md, "Faults: lost measurements, solver failure,
wave-off").

Modes (the ``mode`` block of the ``nominal_input`` message):

* :data:`NOMINAL` (0): the QP's plan.
* :data:`FALLBACK` (1): the previous plan shifted by one MPC step and completed by the
  terminal law ``u = K_t x_N`` (``planner.shifted_plan``): the candidate of the
  recursive-feasibility argument, inside the tightened sets when the previous plan
  was (X_f is invariant under ``K_t``).
* :data:`WAVEOFF` (2): the approach is abandoned for good (latched): the nominal input
  is the go-around of :class:`WaveOff` (a QP on the deviation from a steady climb, held
  to the go-around's constraints) instead of the approach's plan.

The wave-off starts when the first QP fails (there is no plan to shift: the nominal
state lies outside the feasible set, the precondition of the guarantee), when the
shifted plan itself is not inside the tightened sets (the planned trajectory is
infeasible), or when ``max_fallbacks`` fallback plans in a row were flown and the QP
fails once more, or when the MPC is told to (:meth:`PlanSupervisor.request_waveoff`:
the graph's intrusion alarm, docs/security.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

NOMINAL, FALLBACK, WAVEOFF = 0, 1, 2
MODE_NAMES = {NOMINAL: "nominal", FALLBACK: "fallback", WAVEOFF: "waveoff"}
# rigid-body states of the ROM (rompc_core.vehicle.RIGID_STATES): dp_x, dp_z, dtheta, dp_x_dot, ...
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
    """The go-around: a QP of eq. (14) on the deviation from a steady climb.

    The climb: the nominal ROM's steady state at ``climb_rate`` (m/s, up, relative to the
    glideslope; ``dp_x_dot = 0``) through the position ``x_bar`` had when the wave-off
    began.  With the MPC model ``x+ = A x + B u`` (0.05 s, eq. 13), ``(x_c, u_c)`` solves
    ``A x_c + B u_c = x_c + climb_rate T e_{dp_z}`` (the positions are integrators, so
    their columns of ``A - I`` vanish and the remaining ``n`` unknowns are fixed), and
    ``x_ref_j = x_c + [p_x0, p_z0 + climb_rate T j, 0, ...]`` is a trajectory of the model
    under ``u_c``.  The deviation ``z = x_bar - x_ref_j``, ``v = u_bar - u_c`` has the same
    dynamics, so the go-around is the approach's QP in ``(z, v)`` with the go-around's
    constraints (docs/synthesis.md §6): every tightened row of the approach (at the
    samples and between them, on the inputs) shifted by the climb, ``hx z <= hx_rhs - hx
    x_ref_0``, ``hu v <= hu_rhs - hu u_c``, except the upper bound of ``dp_z``, which the
    climb leaves on purpose (the lower bound is kept with its value at the start, which
    the climb only loosens); the terminal set ``lambda X_f`` with the largest ``lambda <=
    1`` that keeps it inside the shifted rows (``X_f`` is invariant under ``K_t``, and so
    is every scaled copy; it is admissible for the unshifted rows, so the ratio of each
    shifted bound to its unshifted one is a valid ``lambda``).  The QP is time-invariant
    in ``z``, so it is recursively feasible once its first solve is: the nominal then stays
    in the tightened go-around set, and the tube keeps the aircraft in the original one.
    If the first solve fails (the approach state was too far from the climb), the clipped
    climb law ``u_bar = clip_Ubar(u_c + K_t z)`` is flown instead and says so in its
    status: nothing proven then.  (The clipped law alone overshot the pitch-rate bound by
    50-70 % on the default and level-1 bundles: 15-17 deg/s against 10.)
    """

    def __init__(self, data: Any, dt: float, climb_rate: float = DEFAULT_CLIMB_RATE) -> None:
        from rompc_core.mpc import MPCData

        if not isinstance(data, MPCData):
            raise TypeError(f"wave-off: data must be an MPCData, got {type(data).__name__}")
        if data.K_t is None:
            raise ValueError("wave-off: the planner has no terminal law K_t")
        n, m = data.n, data.m
        if not np.isfinite(climb_rate) or climb_rate <= 0.0:
            # a go-around climbs; the QP's dp_z floor at its start value relies on it
            raise ValueError(
                f"wave-off: climb_rate must be a positive number of m/s, got {climb_rate}"
            )
        if not np.isfinite(dt) or dt <= 0.0:
            raise ValueError(f"wave-off: dt must be a positive number of seconds, got {dt}")
        a_i = data.A - np.eye(n)
        if np.any(a_i[:, [I_PX, I_PZ]] != 0.0):
            raise ValueError("wave-off: the positions dp_x, dp_z must be integrators of the model")
        self.data = data
        self.n, self.m = n, m
        self.A, self.B, self.K_t = data.A, data.B, data.K_t
        self.lo, self.hi = input_box(data.hu, data.hu_rhs)
        self.climb_rate, self.dt = float(climb_rate), float(dt)
        free = [i for i in range(n) if i not in (I_PX, I_PZ)]
        rhs = np.zeros(n)
        rhs[I_PZ] = self.climb_rate * self.dt
        sol = np.linalg.solve(np.hstack([a_i[:, free], self.B]), rhs)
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
        self.planner = None  # the go-around QP, built at the start (it needs p0)
        self.scale = np.nan  # lambda of the terminal set
        self.qp_failures = 0  # go-around QPs that failed: the clipped law was flown

    @classmethod
    def from_planner(
        cls, planner: Any, dt: float, climb_rate: float = DEFAULT_CLIMB_RATE
    ) -> WaveOff:
        """From an ``rompc_core.mpc.ROMPC`` whose model steps ``dt`` seconds."""
        return cls(planner.data, dt, climb_rate)

    @property
    def started(self) -> bool:
        return self.p0 is not None

    def reference(self, j: int) -> np.ndarray:
        """``x_ref`` ``j`` MPC steps after the start."""
        ref = self.x_c.copy()
        ref[I_PX] += self.p0[0]
        ref[I_PZ] += self.p0[1] + self.climb_rate * self.dt * j
        return ref

    def go_around_data(self, p0: np.ndarray) -> tuple[Any, float]:
        """``(MPCData of the go-around QP in z, lambda)`` for the start positions ``p0``
        (class docstring); ``lambda <= 0`` means no admissible terminal set (no QP)."""
        from dataclasses import replace

        d = self.data
        ref0 = self.x_c.copy()
        ref0[[I_PX, I_PZ]] = p0
        keep = ~((d.hx[:, I_PZ] > 0.0) & (np.count_nonzero(d.hx, axis=1) == 1))  # dp_z upper
        hx, hx_rhs = d.hx[keep], d.hx_rhs[keep] - d.hx[keep] @ ref0
        hu_rhs = d.hu_rhs - d.hu @ self.u_c
        ratios = np.concatenate([hx_rhs / d.hx_rhs[keep], hu_rhs / d.hu_rhs])
        scale = float(min(1.0, ratios.min()))
        data = replace(d, hx=hx, hx_rhs=hx_rhs, hu_rhs=hu_rhs, gf=max(scale, 1e-12) * d.gf)
        return data, scale

    def law(self, xbar: np.ndarray, j: int) -> np.ndarray:
        """The clipped climb law (the fallback): ``u_bar`` at step ``j`` from ``x_bar``."""
        return np.clip(self.u_c + self.K_t @ (xbar - self.reference(j)), self.lo, self.hi)

    def next_input(
        self, xbar: np.ndarray, horizon: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u_bar, x_plan (N+1, n), u_plan (N, m))`` of the next MPC step; starts the
        wave-off on the first call (the go-around QP, or the clipped law if it fails)."""
        from rompc_core.mpc import ROMPC

        xbar = np.asarray(xbar, dtype=float)
        if self.p0 is None:
            self.p0 = xbar[[I_PX, I_PZ]].copy()
            data, self.scale = self.go_around_data(self.p0)
            self.planner = ROMPC(data) if self.scale > 0.0 else None
        refs = np.array([self.reference(self.j + i) for i in range(horizon + 1)])
        sol = None if self.planner is None else self.planner.solve(xbar - refs[0])
        if sol is not None and sol.ok and sol.x_plan.shape[0] == horizon + 1:
            self.j += 1
            return sol.u0 + self.u_c, sol.x_plan + refs, sol.u_plan + self.u_c
        self.qp_failures += 1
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
        self.requested: str | None = None  # request_waveoff: why, until the next decision
        self._last_ok = None

    @property
    def mode(self) -> int:
        if self.waveoff_step is not None:
            return WAVEOFF
        return FALLBACK if self.consecutive else NOMINAL

    @property
    def waved_off(self) -> bool:
        return self.waveoff_step is not None

    def request_waveoff(self, reason: str) -> bool:
        """Wave off at the next decision whatever the QP gives (an alarm from outside the
        loop: an intrusion, docs/security.md); False when there is no wave-off to fly."""
        if self.waveoff is None:
            return False
        if not self.waved_off and self.requested is None:
            self.requested = str(reason)
        return True

    def decide(
        self, k: int, xbar: np.ndarray, sol: Any = None, failed: str | None = None
    ) -> Decision:
        """The decision at grid substep ``k``: ``sol`` the QP's solution (None once waved
        off), ``failed`` why it cannot be used (None: it is ok)."""
        if self.waved_off:
            return self._waveoff(k, xbar, "")
        if self.requested is not None:
            return self._waveoff(k, xbar, self.requested)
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
