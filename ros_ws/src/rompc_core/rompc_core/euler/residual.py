"""Semi-discrete ALE Euler residual on the moving O-grid (paper eq. 1).

``A dw/dt + F(w, xi, xi_dot) = 0`` with ``A`` the (constant, rigid motion) cell
areas and ``F`` the sum over each cell's faces of the outward ALE Roe flux times
the face length.  Boundary conditions by two layers of ghost cells:

* slip wall (``j = 0``): the wall flux is the pressure flux of a wall moving with
  the mesh, ``[0, p_w n, p_w v_wall.n]``, with the wall pressure extrapolated
  linearly from the centroids of the first two cells (second order; it keeps the
  normal pressure gradient that the wall's curvature demands, which a mirror ghost
  would set to zero and so create spurious entropy at the leading edge).  For the
  reconstruction at the first interior face the ghost cell carries the velocity
  mirrored about the moving wall, ``u_g = u - 2 ((u - v_wall).n) n``, and density and
  pressure extrapolated linearly;
* characteristic far field (``j = n_j``): the ghost state is the free stream and the
  upwind flux takes the incoming characteristics from it and the outgoing ones from
  the interior.

Arrays are (4, n_i, n_j) in solver units (see :mod:`rompc_core.euler.gas`); the state
vector used by the linear algebra interleaves the four variables per cell:
``index = 4 * (i * n_j + j) + k``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from rompc_core.euler.flux import FluxOptions, roe_flux
from rompc_core.euler.gas import GAMMA, conservative, freestream_primitive, primitive
from rompc_core.euler.geometry import CellGeometry
from rompc_core.euler.jacobian import colour_cells, structured_jacobian
from rompc_core.euler.motion import moved_points, point_velocity, rotate
from rompc_core.euler.reconstruction import muscl_pair

WALL_KINDS = ("slip", "farfield")


@dataclass(frozen=True)
class FlowCondition:
    """Free stream in the body's reference frame: Mach number and angle of attack (rad)."""

    mach: float
    alpha: float

    def __post_init__(self) -> None:
        if not np.isfinite(self.mach) or not 0.0 < self.mach < 1.0:
            raise ValueError(
                f"flow.mach must be subsonic, 0 < M < 1 (the scheme and far field assume "
                f"subsonic flow), got {self.mach}"
            )
        if not np.isfinite(self.alpha) or abs(self.alpha) > np.radians(20.0):
            raise ValueError(
                f"flow.alpha must be finite and within +-20 deg (attached inviscid flow), "
                f"got {np.degrees(self.alpha)} deg"
            )


@dataclass
class EulerResidual:
    """The residual ``F(w, xi, xi_dot)`` of eq. (1) and the wall loads it implies.

    ``centre``: body reference point (centre of mass) in chords.  ``wall``: ``"slip"``
    for the section, ``"farfield"`` to replace it by free stream (free-stream
    preservation checks).
    """

    mesh: CellGeometry
    flow: FlowCondition
    centre: np.ndarray
    options: FluxOptions = field(default_factory=FluxOptions)
    wall: str = "slip"
    gamma: float = GAMMA

    def __post_init__(self) -> None:
        if self.wall not in WALL_KINDS:
            raise ValueError(f"wall must be one of {WALL_KINDS}, got {self.wall!r}")
        self.centre = np.asarray(self.centre, dtype=float)
        self.q_inf = freestream_primitive(self.flow.mach, self.flow.alpha, self.gamma)
        self.w_inf = conservative(self.q_inf, self.gamma)

    # -- state helpers -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        return (4, self.mesh.ni, self.mesh.nj)

    def freestream_state(self) -> np.ndarray:
        return np.broadcast_to(self.w_inf[:, None, None], self.shape).copy()

    def to_vector(self, w: np.ndarray) -> np.ndarray:
        """(4, ni, nj) -> interleaved vector."""
        return np.moveaxis(w, 0, -1).reshape(-1)

    def to_field(self, vec: np.ndarray) -> np.ndarray:
        """Interleaved vector -> (4, ni, nj)."""
        return np.moveaxis(vec.reshape(self.mesh.ni, self.mesh.nj, 4), -1, 0)

    def cell_areas_vector(self) -> np.ndarray:
        """Diagonal of ``A0`` in the interleaved ordering."""
        return np.repeat(self.mesh.area.reshape(-1), 4)

    # -- what the steady solver needs of a discretisation (2-D and 3-D alike) ----------
    @property
    def n_state(self) -> int:
        return 4 * self.mesh.ni * self.mesh.nj

    def mass_vector(self) -> np.ndarray:
        """Diagonal of the mass matrix of eq. (1): the cell areas."""
        return self.cell_areas_vector()

    def state_jacobian(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> sp.csr_matrix:
        """``dF/dw`` at ``(w, xi, xi_dot)`` (interleaved ordering), exact (complex step)."""
        colours = colour_cells(self.mesh.ni, self.mesh.nj)
        return structured_jacobian(lambda wc: self.residual(wc, xi, xi_dot), w, colours)

    def fill_order(self) -> np.ndarray:
        """Fill-reducing order of the unknowns for sparse LU (grid nested dissection)."""
        from rompc_core.sparse_lu import grid_permutation

        return grid_permutation(self.mesh.ni, self.mesh.nj)

    # -- geometry under motion -----------------------------------------------------
    def _faces(self, xi: np.ndarray, xi_dot: np.ndarray):
        m = self.mesh
        jn = rotate(xi[2], m.jface_normal)
        inn = rotate(xi[2], m.iface_normal)
        _, jarm = moved_points(m.jface_mid, xi, self.centre)
        _, iarm = moved_points(m.iface_mid, xi, self.centre)
        jvel = point_velocity(jarm, xi_dot)
        ivel = point_velocity(iarm, xi_dot)
        return jn, jvel, jarm, inn, ivel

    # -- residual ------------------------------------------------------------------
    def _padded_primitive(self, w: np.ndarray, jn0: np.ndarray, jvel0: np.ndarray) -> np.ndarray:
        q = primitive(w, self.gamma)
        ni = self.mesh.ni
        dtype = np.result_type(q, jn0, jvel0)
        far = np.broadcast_to(self.q_inf[:, None, None], (4, ni, 2)).astype(dtype)
        if self.wall == "slip":
            q0, q1 = q[:, :, :1], q[:, :, 1:2]
            nx, ny = jn0[0][:, None], jn0[1][:, None]
            gx, gy = jvel0[0][:, None], jvel0[1][:, None]
            urel = (q0[1] - gx) * nx + (q0[2] - gy) * ny
            g1 = np.stack(
                [
                    2.0 * q0[0] - q1[0],
                    q0[1] - 2.0 * urel * nx,
                    q0[2] - 2.0 * urel * ny,
                    2.0 * q0[3] - q1[3],
                ]
            )
            ghost = np.concatenate([g1, g1], axis=2)  # j = -2 only feeds the unused wall MUSCL
        else:
            ghost = far
        return np.concatenate([ghost.astype(dtype), q.astype(dtype), far], axis=2)

    def _jface_fluxes(self, qp: np.ndarray, jn, jvel, j0: int, j1: int) -> np.ndarray:
        """Fluxes through j-faces ``j0 .. j1 - 1`` (padded index of the left cell is j + 1)."""
        ql, qr = muscl_pair(
            qp[:, :, j0:j1],
            qp[:, :, j0 + 1 : j1 + 1],
            qp[:, :, j0 + 2 : j1 + 2],
            qp[:, :, j0 + 3 : j1 + 3],
        )
        return roe_flux(
            ql, qr, jn[:, :, j0:j1], jvel[:, :, j0:j1], self.flow.mach, self.options, self.gamma
        )

    def _wall_flux(self, qp: np.ndarray, jn0: np.ndarray, jvel0: np.ndarray) -> np.ndarray:
        """Flux per unit length through the wall faces (4, ni, 1), towards +j."""
        d0 = self.mesh.wall_distance[:, :1]
        d1 = self.mesh.wall_distance[:, 1:2]
        p0, p1 = qp[3, :, 2:3], qp[3, :, 3:4]
        p_wall = p0 - (p1 - p0) * d0 / (d1 - d0)
        nx, ny = jn0[0][:, None], jn0[1][:, None]
        vn = jvel0[0][:, None] * nx + jvel0[1][:, None] * ny
        return np.stack([0.0 * p_wall, p_wall * nx, p_wall * ny, p_wall * vn])

    def _all_jface_fluxes(self, qp: np.ndarray, jn, jvel) -> np.ndarray:
        nj = self.mesh.nj
        if self.wall == "slip":
            interior = self._jface_fluxes(qp, jn, jvel, 1, nj + 1)
            wall = self._wall_flux(qp, jn[:, :, 0], jvel[:, :, 0])
            return np.concatenate([wall.astype(interior.dtype), interior], axis=2)
        return self._jface_fluxes(qp, jn, jvel, 0, nj + 1)

    def residual(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> np.ndarray:
        """``F(w, xi, xi_dot)``, shape (4, ni, nj)."""
        xi = np.zeros(3) if xi is None else xi
        xi_dot = np.zeros(3) if xi_dot is None else xi_dot
        m = self.mesh
        nj = m.nj
        jn, jvel, _, inn, ivel = self._faces(xi, xi_dot)
        qp = self._padded_primitive(w, jn[:, :, 0], jvel[:, :, 0])
        fj = self._all_jface_fluxes(qp, jn, jvel) * m.jface_length
        q = qp[:, :, 2 : nj + 2]
        ql, qr = muscl_pair(np.roll(q, 2, axis=1), np.roll(q, 1, axis=1), q, np.roll(q, -1, axis=1))
        fi = roe_flux(ql, qr, inn, ivel, self.flow.mach, self.options, self.gamma)
        fi = fi * m.iface_length
        return fj[:, :, 1:] - fj[:, :, :-1] + np.roll(fi, -1, axis=1) - fi

    def residual_and_loads(
        self, w: np.ndarray, xi: np.ndarray, xi_dot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(F(w, xi, xi_dot), loads(w, xi, xi_dot))`` from one evaluation of the faces,
        the ghost cells and the wall flux: what the nonlinear plant needs every Newton
        iteration (equal to :meth:`residual` and :meth:`loads`, tested)."""
        m = self.mesh
        nj = m.nj
        jn, jvel, jarm, inn, ivel = self._faces(xi, xi_dot)
        qp = self._padded_primitive(w, jn[:, :, 0], jvel[:, :, 0])
        fj_unit = self._all_jface_fluxes(qp, jn, jvel)
        fj = fj_unit * m.jface_length
        q = qp[:, :, 2 : nj + 2]
        ql, qr = muscl_pair(np.roll(q, 2, axis=1), np.roll(q, 1, axis=1), q, np.roll(q, -1, axis=1))
        fi = roe_flux(ql, qr, inn, ivel, self.flow.mach, self.options, self.gamma)
        fi = fi * m.iface_length
        res = fj[:, :, 1:] - fj[:, :, :-1] + np.roll(fi, -1, axis=1) - fi
        return res, self._loads_from_wall_flux(fj_unit[:, :, :1], jn, jarm).sum(axis=(1, 2))

    def _loads_from_wall_flux(self, f0: np.ndarray, jn: np.ndarray, jarm: np.ndarray) -> np.ndarray:
        length = self.mesh.jface_length[:, :1]
        p_inf = self.q_inf[3]
        fx = -(f0[1] - p_inf * jn[0, :, :1]) * length
        fz = -(f0[2] - p_inf * jn[1, :, :1]) * length
        rx, rz = jarm[0, :, :1], jarm[1, :, :1]
        moment = rz * fx - rx * fz
        return np.stack([fx, fz, moment])

    # -- loads ---------------------------------------------------------------------
    def wall_face_loads(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> np.ndarray:
        """Per wall face: force on the body (x, z) and nose-up moment about the c.g.

        The force is the momentum the wall flux carries from the fluid into the wall,
        minus the free-stream pressure (whose integral over the closed wall is zero),
        so the loads are consistent with the discrete momentum balance.
        Shape (3, ni, 1), solver units per unit span.
        """
        xi = np.zeros(3) if xi is None else xi
        xi_dot = np.zeros(3) if xi_dot is None else xi_dot
        jn, jvel, jarm, _, _ = self._faces(xi, xi_dot)
        qp = self._padded_primitive(w, jn[:, :, 0], jvel[:, :, 0])
        if self.wall == "slip":
            f0 = self._wall_flux(qp, jn[:, :, 0], jvel[:, :, 0])  # (4, ni, 1)
        else:
            f0 = self._jface_fluxes(qp, jn, jvel, 0, 1)
        return self._loads_from_wall_flux(f0, jn, jarm)

    def loads(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> np.ndarray:
        """Total ``[f_x, f_z, M]`` per unit span on the body, solver units."""
        return self.wall_face_loads(w, xi, xi_dot).sum(axis=(1, 2))

    def wall_pressure_coefficient(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Surface x/c and Cp at the wall faces (reference position), from the wall flux."""
        f = self.wall_face_loads(w)
        m = self.mesh
        n = m.jface_normal[:, :, 0]
        length = m.jface_length[:, 0]
        # force on the body = -(p - p_inf) n L  ->  p - p_inf = -(f . n) / L
        dp = -(f[0, :, 0] * n[0] + f[1, :, 0] * n[1]) / length
        qdyn = 0.5 * self.flow.mach**2
        return m.jface_mid[0, :, 0], dp / qdyn

    def local_time_step(self, w: np.ndarray) -> np.ndarray:
        """Cell time step for CFL = 1: area / sum over faces of (|u.n| + c) length."""
        q = primitive(np.real(w), self.gamma)
        c = np.sqrt(self.gamma * q[3] / q[0])
        speed = np.sqrt(q[1] ** 2 + q[2] ** 2) + c
        return self.mesh.area / (speed * self.cell_perimeter())

    def cell_perimeter(self) -> np.ndarray:
        """Sum of each cell's four face lengths (ni, nj), chords."""
        m = self.mesh
        return (
            m.jface_length[:, 1:]
            + m.jface_length[:, :-1]
            + m.iface_length
            + np.roll(m.iface_length, -1, axis=0)
        )
