"""Initial conditions of the two simulation scenarios of paper V.C.

**Scenario A** (V.C.1): the UAV flies the desired glideslope shifted by
``dp_x = +10 m`` (behind) and ``dp_z = -5 m`` (below).  Position does not enter the
loads (the translation columns of the FOM vanish), so this is an equilibrium of
the linear FOM with zero fluid perturbation and zero input; the nominal ROM and
the estimator start at the same shifted equilibrium.

**Scenario B** (V.C.2): the UAV has intercepted the glideslope while still flying
the equilibrium of another glideslope, ``V = 35 m/s``, ``gamma = -2 deg`` (5 m/s too
fast, too shallow).  In the relative frame R (docs/conventions.md, section 1) that
equilibrium is a *linear FOM steady state with constant velocity*:

* Relative velocity.  In (forward, up) components the UAV moves with
  ``V (cos gamma, sin gamma)`` and R with ``V0 (cos gamma0, sin gamma0)``; the
  difference ``Delta`` projected on ``r_x = -(cos theta0, sin theta0)`` and
  ``r_z = (-sin theta0, cos theta0)`` gives ``[dp_x_dot, dp_z_dot]``.  Faster means
  moving forward, i.e. ``dp_x_dot < 0`` (x is aft); shallower means ``dp_z_dot > 0``.
* Steady state.  With ``dxi_dot = [dp_x_dot, dp_z_dot, 0]`` fixed, the unknowns are
  ``dtheta``, the two inputs ``u_B`` and the fluid state ``dw``; the equations are the
  dynamic rows of ``E x' = A x + B u`` with ``x' = [dxi_dot; 0; 0]``::

      A[3:, 2] dtheta + B[3:] u_B + A[3:, 6:] dw = E[3:] x'_target - A[3:, 3:5] [dp_x_dot, dp_z_dot]

  (``n - 3`` equations, ``1 + 2 + n_CFD`` unknowns).  In the FOM's descriptor form
  the three rigid-body rows read ``E0 xi + E1 xi_dot + P0 dw + B0 u_B = 0`` and the
  fluid rows ``0 = -H0 dw - G0 xi - C0 xi_dot`` (eq. 3 with ``dw' = 0``); the standard
  form gives the same solution.  The matrix is bordered: three dense leading
  columns ``[A[3:, 2], B[3:]]`` and rows, then the fluid block ``A[6:, 6:]``, so it is
  solved with :class:`rompc_core.sparse_lu.BorderedLU` (in the model's fluid order)
  when the order is given, otherwise with SuperLU.  The kinematic rows 0..2
  (``dxi' = dxi_dot``) hold by construction and are checked in the residual.
  Positions do not enter (checked: the columns of ``A`` for ``dp_x, dp_z`` vanish),
  so the trajectory ``x(t) = x_ss + t [dp_x_dot, dp_z_dot, 0, ...]`` solves the FOM
  exactly, and backward Euler reproduces it exactly too.
* Timing.  The intercept is at ``t = 0`` (``dp = 0`` there), so the plant starts at
  ``t = -50 s`` with ``dp = -50 s * dp_dot``.
* Hand-over (docs/synthesis.md, "Scenario B's hand-over").  The ROM has the same
  constant-velocity steady state ``(x_bar_B, u_bar_B)`` (same equations on ``A^r``,
  ``B^r``; with the static correction ``V x_bar_B`` equals the FOM's to round-off).
  Before ``t = 0`` the nominal ROM flies it open loop from ``x_bar_B`` at ``t = -50 s``
  (``u_bar = u_bar_B``), the estimator starts there too, and the plant is flown by
  eq. (16), ``u = u_bar_B + K (x_hat - x_bar)``: the tube controller tracks the
  pre-intercept flight.  ``x_bar`` at ``t = 0`` therefore does not depend on the
  disturbance and noise history, so the first QP's feasibility is one deterministic
  fact, proven offline (:mod:`offline.synthesis.handover`), and the error bounds hold
  from ``t = 0`` on because the pre-intercept nominal obeys their assumptions.
  (Paper V.C.2 flies ``u_B`` open loop and starts the estimator and the nominal ROM
  from the first measurement; under disturbances the plant then drifts for 50 s and
  the nominal state handed over can lie outside the QP's feasible set: 24 of 1,108
  flights on the default model.)

All quantities SI and radians; ``u_B`` is a perturbation of the trim command
``[dT_c, dM_c]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rompc_core.sparse_lu import BorderedLU
from rompc_core.systems import DescriptorSystem
from rompc_core.vehicle import N_RIGID

SCENARIO_A_SHIFT = (10.0, -5.0)  # paper V.C.1: dp_x = +10 m, dp_z = -5 m
SCENARIO_B_FLIGHT = (35.0, np.radians(-2.0))  # paper V.C.2: V = 35 m/s, gamma = -2 deg
SCENARIO_B_LEAD = 50.0  # s of pre-intercept flight (paper V.C.2)


@dataclass
class Scenario:
    """Where a closed-loop simulation starts.

    ``xhat0``/``xbar0`` ``None`` means: initialise both from the first measurement,
    ``[y^f; 0]``.  For ``t_start < 0`` the nominal ROM flies the constant ``ubar_pre``
    until ``t = 0``, when the MPC takes over, and eq. (16) flies the plant throughout.
    """

    name: str
    xf0: np.ndarray
    n_rom: int
    xhat0: np.ndarray | None = None
    xbar0: np.ndarray | None = None
    t_start: float = 0.0
    ubar_pre: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.xf0 = np.asarray(self.xf0, dtype=float)
        # any plant: the UAV's (n >= 6 rigid-body states first) or a generic LTI plant's
        if self.xf0.ndim != 1 or self.xf0.size == 0:
            raise ValueError(f"scenario.xf0 must be a state vector, got shape {self.xf0.shape}")
        if isinstance(self.n_rom, bool) or int(self.n_rom) != self.n_rom or self.n_rom < 1:
            raise ValueError(f"scenario.n_rom must be a positive integer, got {self.n_rom}")
        if (self.xhat0 is None) != (self.xbar0 is None):
            raise ValueError("scenario.xhat0 and scenario.xbar0 must be both given or both None")
        for name in ("xhat0", "xbar0"):
            val = getattr(self, name)
            if val is not None:
                val = np.asarray(val, dtype=float)
                if val.shape != (self.n_rom,):
                    raise ValueError(
                        f"scenario.{name} must have length n_rom = {self.n_rom}, got {val.shape}"
                    )
                setattr(self, name, val)
        if not np.isfinite(self.t_start) or self.t_start > 0.0:
            raise ValueError(f"scenario.t_start must be <= 0 s, got {self.t_start}")
        if self.t_start < 0.0 and self.ubar_pre is None:
            raise ValueError(
                "scenario.ubar_pre is required when t_start < 0 (pre-intercept flight)"
            )
        if self.ubar_pre is not None:
            self.ubar_pre = np.asarray(self.ubar_pre, dtype=float).ravel()
            if not np.all(np.isfinite(self.ubar_pre)):
                raise ValueError(f"scenario.ubar_pre must be finite, got {self.ubar_pre}")

    @property
    def init_from_measurement(self) -> bool:
        return self.xhat0 is None


def scenario_a(
    n_rom: int, fom_n: int, dp_x: float = SCENARIO_A_SHIFT[0], dp_z: float = SCENARIO_A_SHIFT[1]
) -> Scenario:
    """Paper V.C.1: FOM, ROM and estimator at the glideslope shifted by ``(dp_x, dp_z)``."""
    if fom_n < N_RIGID:
        raise ValueError(f"scenario_a: fom_n must be at least {N_RIGID}, got {fom_n}")
    xf0 = np.zeros(fom_n)
    xf0[:2] = dp_x, dp_z
    xr0 = np.zeros(n_rom)
    xr0[:2] = dp_x, dp_z
    return Scenario(
        name="A",
        xf0=xf0,
        n_rom=n_rom,
        xhat0=xr0.copy(),
        xbar0=xr0.copy(),
        info={"dp_x": float(dp_x), "dp_z": float(dp_z)},
    )


def relative_velocity(
    v: float, gamma: float, v0: float, gamma0: float, theta0: float
) -> tuple[float, float]:
    """``[dp_x_dot, dp_z_dot]`` (m/s, R components) of flight at ``(v, gamma)`` relative to R."""
    delta = v * np.array([np.cos(gamma), np.sin(gamma)]) - v0 * np.array(
        [np.cos(gamma0), np.sin(gamma0)]
    )
    r_x = -np.array([np.cos(theta0), np.sin(theta0)])
    r_z = np.array([-np.sin(theta0), np.cos(theta0)])
    return float(delta @ r_x), float(delta @ r_z)


@dataclass
class SteadyState:
    """A constant-velocity steady state of the linear FOM (positions zero)."""

    x: np.ndarray  # full-order state, dp = 0
    u: np.ndarray  # input that holds it
    xdot: np.ndarray  # its time derivative [xi_dot; 0; 0]
    residual: float  # max |A x + B u - E xdot| / max(|A| |x| + |B| |u|)


def linear_steady_state(
    sys: DescriptorSystem, dp_dot: tuple[float, float], order: np.ndarray | None = None
) -> SteadyState:
    """Steady state of ``E x' = A x + B u`` moving with ``[dp_x_dot, dp_z_dot]`` (module doc)."""
    n = sys.A.shape[0]
    m = sys.B.shape[1]
    if n <= N_RIGID or m != 2:
        raise ValueError(
            f"linear_steady_state: needs a FOM with {N_RIGID} rigid-body states first and 2 "
            f"inputs, got n = {n}, m = {m}"
        )
    a = sp.csr_matrix(sys.A)
    e = sp.csr_matrix(sys.E)
    trans = a[:, :2]
    if trans.nnz and np.max(np.abs(trans.data)) > 0.0:
        raise ValueError(
            "linear_steady_state: sys.A has non-zero dp_x/dp_z columns, so the loads depend on "
            "position and no constant-velocity steady state exists"
        )
    vel = np.asarray(dp_dot, dtype=float)
    if vel.shape != (2,) or not np.all(np.isfinite(vel)):
        raise ValueError(f"linear_steady_state: dp_dot must be two finite numbers, got {dp_dot}")
    xdot = np.zeros(n)
    xdot[:2] = vel
    x_known = np.zeros(n)
    x_known[3:5] = vel
    rows = slice(3, n)
    mat = sp.hstack([a[rows, 2:3], sp.csr_matrix(sys.B[3:]), a[rows, N_RIGID:]], format="csr")
    rhs = e[rows] @ xdot - a[rows] @ x_known
    if order is not None:
        z = BorderedLU(mat, order, n_head=3).solve(rhs)
    else:
        z = spla.splu(sp.csc_matrix(mat)).solve(rhs)
    x = x_known.copy()
    x[2] = z[0]
    u = z[1:3].copy()
    x[N_RIGID:] = z[3:]
    res = a @ x + sys.B @ u - e @ xdot
    scale = abs(a) @ np.abs(x) + np.abs(sys.B) @ np.abs(u)
    rel = float(np.max(np.abs(res)) / max(float(np.max(scale)), 1e-300))
    return SteadyState(x=x, u=u, xdot=xdot, residual=rel)


def rom_steady_state(ar: np.ndarray, br: np.ndarray, dp_dot: tuple[float, float]) -> SteadyState:
    """The constant-velocity steady state of the ROM ``x' = A^r x + B^r u`` (dense)."""
    n = ar.shape[0]
    rom = DescriptorSystem(E=sp.identity(n), A=ar, B=br, C=np.eye(n)[:N_RIGID])
    return linear_steady_state(rom, dp_dot)


def flight_steady_state(
    fom: DescriptorSystem,
    *,
    theta0: float,
    v0: float,
    gamma0: float,
    v: float = SCENARIO_B_FLIGHT[0],
    gamma: float = SCENARIO_B_FLIGHT[1],
    order: np.ndarray | None = None,
) -> tuple[tuple[float, float], SteadyState]:
    """The velocity relative to the glideslope trim ``(theta0, v0, gamma0)`` of the
    flight at ``(v, gamma)`` (default: scenario B's) and the FOM's steady state along it
    (positions zero): where :func:`scenario_b` starts the plant."""
    dp_dot = relative_velocity(v, gamma, v0, gamma0, theta0)
    return dp_dot, linear_steady_state(fom, dp_dot, order=order)


def scenario_b(
    fom: DescriptorSystem,
    rom_ar: np.ndarray,
    rom_br: np.ndarray,
    *,
    theta0: float,
    v0: float,
    gamma0: float,
    v: float = SCENARIO_B_FLIGHT[0],
    gamma: float = SCENARIO_B_FLIGHT[1],
    lead: float = SCENARIO_B_LEAD,
    order: np.ndarray | None = None,
) -> Scenario:
    """Paper V.C.2 with the hand-over of the module docstring: the plant at the FOM's
    ``(v, gamma)`` steady state, the estimator and the nominal ROM at the ROM's, from
    ``t = -lead`` to the intercept at 0.

    ``theta0``, ``v0``, ``gamma0`` (rad, m/s, rad) describe the glideslope trim of the
    linear model (:func:`flight_from_meta` reads them from ``LinearAeroModel.meta``).
    """
    if not np.isfinite(lead) or lead <= 0.0:
        raise ValueError(f"scenario_b: lead must be a positive number of seconds, got {lead}")
    dp_dot, ss = flight_steady_state(
        fom, theta0=theta0, v0=v0, gamma0=gamma0, v=v, gamma=gamma, order=order
    )
    rs = rom_steady_state(rom_ar, rom_br, dp_dot)
    start = -lead * np.asarray(dp_dot)
    xf0 = ss.x.copy()
    xf0[:2] = start
    xbar0 = rs.x.copy()
    xbar0[:2] = start
    return Scenario(
        name="B",
        xf0=xf0,
        n_rom=xbar0.size,
        xhat0=xbar0.copy(),
        xbar0=xbar0,
        t_start=-float(lead),
        ubar_pre=rs.u.copy(),
        info={
            "v": float(v),
            "gamma_deg": float(np.degrees(gamma)),
            "dp_x_dot": dp_dot[0],
            "dp_z_dot": dp_dot[1],
            "dtheta_deg": float(np.degrees(ss.x[2])),
            "u_B": ss.u.tolist(),
            "ubar_B": rs.u.tolist(),
            "steady_state_rel_residual": ss.residual,
            "rom_steady_state_rel_residual": rs.residual,
        },
    )


def flight_from_meta(meta: dict) -> dict[str, float]:
    """``theta0``, ``v0``, ``gamma0`` (SI, rad) from a ``LinearAeroModel.meta`` dict."""
    try:
        return {
            "theta0": float(meta["theta0_rad"]),
            "v0": float(meta["flight"]["v0"]),
            "gamma0": float(np.radians(meta["flight"]["gamma0_deg"])),
        }
    except KeyError as exc:
        raise ValueError(
            f"model meta has no field {exc.args[0]!r} (needed for scenario B)"
        ) from None
