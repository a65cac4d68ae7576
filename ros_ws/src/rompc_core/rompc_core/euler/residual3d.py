"""Semi-discrete ALE Euler residual on the 3-D O-H half-span mesh (paper eq. 1, issue 14).

``V dw/dt + F(w, xi, xi_dot) = 0`` with ``V`` the (rigid, constant) cell volumes and
``F`` the sum over each cell's six faces of the ALE Roe flux
(:func:`rompc_core.euler.flux.roe_flux`, the 2-D scheme's flux with three velocity
components) times the face area, on second-order MUSCL states
(:func:`rompc_core.euler.reconstruction.muscl_pair`, index space, every direction).  The
face's grid speed is its exact swept volume per area, ``(v(x_f).S + omega.M) / |S|``,
which makes the scheme preserve a uniform flow on the rigidly moving mesh to roundoff
(the geometric conservation law, docs/cfd.md section 19).

The mesh is a :class:`rompc_core.euler.geometry3d.CellGeometry3D` (or the generator's
``offline.cfd3d.mesh.Mesh3D``, which has the same attributes), so the nonlinear
aircraft runs it without the mesh generator.

Boundaries, by two ghost layers per direction (``Mesh3D.boundaries`` names them):

* ``wall`` (``j = 0`` on the wing and the tip cap): slip wall moving with the mesh, as the
  2-D section (:mod:`rompc_core.euler.residual`): the flux is ``[0, p_w S, p_w v_g.S]``
  with ``p_w`` extrapolated linearly along the normal from the first two cells; the
  ghost used by the next face's reconstruction mirrors the velocity about the moving
  wall and extrapolates density and pressure;
* ``cut`` (``j = 0`` beyond the tip): the slit is interior; the ghost layers of cell
  ``(i, 0..1, k)`` are the cells ``(ni - 1 - i, 0..1, k)`` across it, so the two fluxes
  of one slit face are computed from the same pair of states and cancel to roundoff;
* ``symmetry`` (``k = 0``, the plane ``y = 0``): the ghosts are the first two cells
  mirrored (``v_y -> -v_y``); the reconstructed states are then mirror images, and the
  Roe flux carries no mass through the plane (exact symmetry of longitudinal flow);
* ``farfield`` (the cylinder ``j = nj`` and the plane ``k = nk``): the ghosts are the
  free stream and the upwind flux takes the incoming characteristics from it.

Units: the solver's (:mod:`rompc_core.euler.gas`: ``rho_inf = c_inf = 1``) with the
vehicle's mean aerodynamic chord as the length; forces in ``rho c^2 L^2``, moments in
``rho c^2 L^3``.  Arrays are (5, ni, nj, nk); the vector used by the linear algebra
interleaves the variables per cell, ``index = 5 * ((i * nj + j) * nk + k) + var``.
The rigid-body coordinates are the 2-D section's: ``xi = [p_x, p_z, theta]`` of the
centre of mass in the relative frame (x aft, z up) and the nose-up pitch.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from rompc_core.euler.flux import FluxOptions, roe_flux
from rompc_core.euler.gas import GAMMA, conservative, freestream_primitive_3d, primitive
from rompc_core.euler.geometry3d import CellGeometry3D
from rompc_core.euler.jacobian import colour_pattern, pattern_jacobian
from rompc_core.euler.reconstruction import muscl_pair
from rompc_core.euler.residual import WALL_KINDS, FlowCondition
from rompc_core.sparse_lu import nested_dissection

NVAR = 5
#: the flux stencil of one cell: itself and two neighbours each way in every direction
CROSS3 = tuple(
    [(0, 0, 0)]
    + [(a, 0, 0) for a in (-2, -1, 1, 2)]
    + [(0, a, 0) for a in (-2, -1, 1, 2)]
    + [(0, 0, a) for a in (-2, -1, 1, 2)]
)


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _rotation(theta) -> np.ndarray:
    """``Rot(theta)`` about +y, nose-up (``offline.cfd3d.mesh.RigidMotion``); complex-safe."""
    c, s = np.cos(theta), np.sin(theta)
    z, o = 0.0 * c, 1.0 + 0.0 * c
    return np.array([[c, z, s], [z, o, z], [-s, z, c]])


@dataclass
class _Faces:
    """Scaled reference metrics of one face direction: unit normal, area, centre, moment y."""

    normal: np.ndarray
    area: np.ndarray
    centre: np.ndarray
    moment_y: np.ndarray


@dataclass
class EulerResidual3D:
    """The residual ``F(w, xi, xi_dot)`` of eq. (1) on the half-span mesh and its loads.

    ``mesh`` in metres; ``length``: the reference length (m) that the solver's unit is
    (default the vehicle's MAC); ``centre``: the centre of mass ``(x, z)`` in metres.
    ``wall = "farfield"`` replaces the wing by free stream (free-stream preservation).
    """

    mesh: CellGeometry3D
    flow: FlowCondition
    centre: np.ndarray
    options: FluxOptions = field(default_factory=FluxOptions)
    wall: str = "slip"
    gamma: float = GAMMA
    length: float | None = None

    def __post_init__(self) -> None:
        if self.wall not in WALL_KINDS:
            raise ValueError(f"wall must be one of {WALL_KINDS}, got {self.wall!r}")
        m = self.mesh
        self.length = float(m.mac if self.length is None else self.length)
        scale = self.length
        self.centre = np.asarray(self.centre, dtype=float).reshape(2)  # m, as given
        self._cg3 = np.array([self.centre[0], 0.0, self.centre[1]]) / scale
        self.q_inf = freestream_primitive_3d(self.flow.mach, self.flow.alpha, self.gamma)
        self.w_inf = conservative(self.q_inf, self.gamma)
        self.volume = m.volume / scale**3
        self.ni, self.nj, self.nk = m.shape
        self.k_tip = m.k_tip
        self._mirror_i = self.ni - 1 - np.arange(self.ni)
        self._pattern: sp.csr_matrix | None = None
        self._colours: np.ndarray | None = None
        faces = {}
        for d in "ijk":
            s = getattr(m, f"{d}face_area") / scale**2
            mag = np.sqrt(_dot(s, s))
            faces[d] = _Faces(
                normal=s / mag,
                area=mag,
                centre=getattr(m, f"{d}face_centre") / scale,
                moment_y=getattr(m, f"{d}face_moment")[1] / scale**3,
            )
        self._faces = faces
        # normal distances of the first two cell centres from the wall faces (pressure
        # extrapolation of the wall flux)
        jf = faces["j"]
        kt = self.k_tip
        n0 = jf.normal[:, :, 0, :kt]
        x0 = jf.centre[:, :, 0, :kt]
        centres = m.centre[:, :, :2, :kt] / scale
        self._d0 = _dot(centres[:, :, 0] - x0, n0)
        self._d1 = _dot(centres[:, :, 1] - x0, n0)
        if np.any(self._d1 <= self._d0) or np.any(self._d0 <= 0.0):
            raise ValueError("mesh: the first two cells at the wall are not ordered outwards")

    # -- state helpers -------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (NVAR, self.ni, self.nj, self.nk)

    @property
    def n_state(self) -> int:
        return NVAR * self.ni * self.nj * self.nk

    def freestream_state(self) -> np.ndarray:
        return np.broadcast_to(self.w_inf[:, None, None, None], self.shape).copy()

    def to_vector(self, w: np.ndarray) -> np.ndarray:
        """(5, ni, nj, nk) -> interleaved vector."""
        return np.moveaxis(w, 0, -1).reshape(-1)

    def to_field(self, vec: np.ndarray) -> np.ndarray:
        """Interleaved vector -> (5, ni, nj, nk)."""
        return np.moveaxis(vec.reshape(self.ni, self.nj, self.nk, NVAR), -1, 0)

    def mass_vector(self) -> np.ndarray:
        """Diagonal of ``V`` (the mass matrix of eq. 1) in the interleaved ordering."""
        return np.repeat(self.volume.reshape(-1), NVAR)

    # -- what the steady solver needs (offline.cfd.steady.Discretisation) ----------
    def _colouring(self) -> tuple[sp.csr_matrix, np.ndarray]:
        if self._pattern is None:
            self._pattern = self.cell_pattern()
            self._colours = colour_pattern(self._pattern)
        return self._pattern, self._colours

    def state_jacobian(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> sp.csr_matrix:
        """``dF/dw`` at ``(w, xi, xi_dot)`` (interleaved), exact: coloured complex steps."""
        pattern, colours = self._colouring()
        return pattern_jacobian(lambda wc: self.residual(wc, xi, xi_dot), w, pattern, colours)

    def fill_order(self) -> np.ndarray:
        """Fill-reducing order of the unknowns: nested dissection of the cell graph
        (:func:`rompc_core.sparse_lu.nested_dissection`), the variables of a cell together."""
        pattern, _ = self._colouring()
        cells = nested_dissection(pattern)
        return (NVAR * cells[:, None] + np.arange(NVAR)).reshape(-1)

    # -- geometry under motion -----------------------------------------------------
    def _moved(self, d: str, xi: np.ndarray, xi_dot: np.ndarray):
        """Unit normal, grid velocity and normal grid speed of the ``d``-faces, and the
        lever arm of their centres about the moved c.g."""
        f = self._faces[d]
        rot = _rotation(xi[2])
        normal = np.tensordot(rot, f.normal, axes=1)
        shape = (3,) + (1,) * (f.centre.ndim - 1)
        arm = np.tensordot(rot, f.centre - self._cg3.reshape(shape), axes=1)
        zero = 0.0 * arm[1]
        vel = np.stack([xi_dot[0] + xi_dot[2] * arm[2], zero, xi_dot[1] - xi_dot[2] * arm[0]])
        # exact swept volume per unit area: v(x_f).n + omega.M / |S| (omega = theta_dot e_y;
        # the y-component of a moment is unchanged by a rotation about y)
        speed = _dot(vel, normal) + xi_dot[2] * f.moment_y / f.area
        return normal, vel, speed, arm

    # -- ghost layers -------------------------------------------------------------
    def _mirror_y(self, q: np.ndarray) -> np.ndarray:
        return np.stack([q[0], q[1], -q[2], q[3], q[4]])

    def _j_padded(self, q: np.ndarray, n0: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """Primitives padded by two ghost layers at ``j = 0`` and at ``j = nj``."""
        kt = self.k_tip
        dtype = np.result_type(q, n0, v0)
        far = np.broadcast_to(self.q_inf[:, None, None, None], (NVAR, self.ni, 2, self.nk))
        slit1 = q[:, self._mirror_i, 0:1, kt:]
        slit2 = q[:, self._mirror_i, 1:2, kt:]
        if self.wall == "slip":
            q0, q1 = q[:, :, 0:1, :kt], q[:, :, 1:2, :kt]
            n = n0[:, :, None, :]
            v = v0[:, :, None, :]
            urel = _dot(q0[1:4] - v, n)
            g1 = np.concatenate(
                [
                    2.0 * q0[:1] - q1[:1],
                    q0[1:4] - 2.0 * urel * n,
                    2.0 * q0[4:] - q1[4:],
                ]
            )
            g2 = g1
        else:
            g1 = g2 = far[:, :, :1, :kt]
        ghost1 = np.concatenate([g1, slit1], axis=3)
        ghost2 = np.concatenate([g2, slit2], axis=3)
        return np.concatenate(
            [ghost2.astype(dtype), ghost1.astype(dtype), q.astype(dtype), far.astype(dtype)],
            axis=2,
        )

    def _k_padded(self, q: np.ndarray) -> np.ndarray:
        """Primitives padded by the mirror ghosts at ``k = 0`` and free stream at ``k = nk``."""
        far = np.broadcast_to(self.q_inf[:, None, None, None], (NVAR, self.ni, self.nj, 2)).astype(
            q.dtype
        )
        return np.concatenate(
            [self._mirror_y(q[..., 1:2]), self._mirror_y(q[..., 0:1]), q, far], axis=3
        )

    # -- fluxes -------------------------------------------------------------------
    def _roe(self, ql, qr, normal, vel, speed) -> np.ndarray:
        return roe_flux(
            ql, qr, normal, vel, self.flow.mach, self.options, self.gamma, grid_normal_speed=speed
        )

    def _wall_flux(self, q: np.ndarray, normal: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Flux per unit area through the wall faces (5, ni, kt), towards +j."""
        p0, p1 = q[4, :, 0, : self.k_tip], q[4, :, 1, : self.k_tip]
        p_wall = p0 - (p1 - p0) * self._d0 / (self._d1 - self._d0)
        return np.stack([0.0 * p_wall, *(p_wall * normal), p_wall * speed])

    def face_fluxes(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fluxes times areas through the ``i``, ``j`` and ``k`` faces, towards ``+d``."""
        xi = np.zeros(3) if xi is None else xi
        xi_dot = np.zeros(3) if xi_dot is None else xi_dot
        fi, fj, fk, *_ = self._face_fluxes(w, xi, xi_dot)
        return fi, fj, fk

    def _face_fluxes(self, w: np.ndarray, xi: np.ndarray, xi_dot: np.ndarray):
        """Fluxes times areas through every face (``(5, ...)`` per direction, towards +d),
        and the wall's flux per unit area with its normals and lever arms."""
        q = primitive(w, self.gamma)
        nj, nk, kt = self.nj, self.nk, self.k_tip
        ni_, vi, si, _ = self._moved("i", xi, xi_dot)
        ql, qr = muscl_pair(np.roll(q, 2, axis=1), np.roll(q, 1, axis=1), q, np.roll(q, -1, axis=1))
        fi = self._roe(ql, qr, ni_, vi, si) * self._faces["i"].area

        nj_, vj, sj, armj = self._moved("j", xi, xi_dot)
        qj = self._j_padded(q, nj_[:, :, 0, :kt], vj[:, :, 0, :kt])
        ql, qr = muscl_pair(
            qj[:, :, 0 : nj + 1], qj[:, :, 1 : nj + 2], qj[:, :, 2 : nj + 3], qj[:, :, 3 : nj + 4]
        )
        fj = self._roe(ql, qr, nj_, vj, sj)
        wall = None
        if self.wall == "slip":
            wall = self._wall_flux(q, nj_[:, :, 0, :kt], sj[:, 0, :kt])
            fj = fj.astype(np.result_type(fj, wall))
            fj[:, :, 0, :kt] = wall
        fj = fj * self._faces["j"].area

        nk_, vk, sk, _ = self._moved("k", xi, xi_dot)
        qk = self._k_padded(q)
        ql, qr = muscl_pair(
            qk[..., 0 : nk + 1], qk[..., 1 : nk + 2], qk[..., 2 : nk + 3], qk[..., 3 : nk + 4]
        )
        fk = self._roe(ql, qr, nk_, vk, sk) * self._faces["k"].area
        return fi, fj, fk, wall, nj_[:, :, 0, :kt], armj[:, :, 0, :kt]

    @staticmethod
    def _divergence(fi: np.ndarray, fj: np.ndarray, fk: np.ndarray) -> np.ndarray:
        return (
            np.roll(fi, -1, axis=1) - fi + fj[:, :, 1:] - fj[:, :, :-1] + fk[..., 1:] - fk[..., :-1]
        )

    def residual(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> np.ndarray:
        """``F(w, xi, xi_dot)``, shape (5, ni, nj, nk)."""
        xi = np.zeros(3) if xi is None else xi
        xi_dot = np.zeros(3) if xi_dot is None else xi_dot
        fi, fj, fk, *_ = self._face_fluxes(w, xi, xi_dot)
        return self._divergence(fi, fj, fk)

    def residual_and_loads(
        self, w: np.ndarray, xi: np.ndarray, xi_dot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(F(w, xi, xi_dot), loads(w, xi, xi_dot))`` from one evaluation of the faces:
        what the nonlinear plant needs every Newton iteration (equal to :meth:`residual`
        and :meth:`loads`, tested)."""
        if self.wall != "slip":
            raise ValueError("residual_and_loads: the problem has no wall (wall = 'farfield')")
        fi, fj, fk, wall, normal, arm = self._face_fluxes(w, xi, xi_dot)
        loads = 2.0 * self._loads_from_wall(wall, normal, arm).sum(axis=(1, 2))
        return self._divergence(fi, fj, fk), loads

    # -- loads --------------------------------------------------------------------
    def wall_face_loads(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> np.ndarray:
        """Per wall face of the half span: force on the body ``(f_x, f_z)`` and nose-up
        moment about the c.g., ``-(p_w - p_inf) S`` and its moment; shape (3, ni, kt)."""
        if self.wall != "slip":
            raise ValueError("wall_face_loads: the problem has no wall (wall = 'farfield')")
        xi = np.zeros(3) if xi is None else xi
        xi_dot = np.zeros(3) if xi_dot is None else xi_dot
        _, _, _, wall, normal, arm = self._face_fluxes(w, xi, xi_dot)
        return self._loads_from_wall(wall, normal, arm)

    def wall_pressure_coefficient(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wall face centres (3, ni, kt; metres, reference position) and the wall pressure
        coefficient ``Cp = (p_w - p_inf) / (M^2 / 2)`` there (ni, kt), from the wall flux
        whose momentum the loads integrate (paper Fig. 10)."""
        if self.wall != "slip":
            raise ValueError("wall_pressure_coefficient: the problem has no wall")
        _, _, _, wall, normal, _ = self._face_fluxes(w, np.zeros(3), np.zeros(3))
        cp = self._wall_overpressure(wall, normal) / (0.5 * self.flow.mach**2)
        return self._faces["j"].centre[:, :, 0, : self.k_tip] * self.length, cp

    def _wall_overpressure(self, wall: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """``p_w - p_inf`` per wall face: the wall flux's momentum is ``p_w n``."""
        return _dot(wall[1:4], normal) - self.q_inf[4]

    def _loads_from_wall(self, wall: np.ndarray, normal: np.ndarray, arm: np.ndarray):
        area = self._faces["j"].area[:, 0, : self.k_tip]
        dp = self._wall_overpressure(wall, normal)
        fx = -dp * normal[0] * area
        fz = -dp * normal[2] * area
        moment = arm[2] * fx - arm[0] * fz
        return np.stack([fx, fz, moment])

    def loads(
        self, w: np.ndarray, xi: np.ndarray | None = None, xi_dot: np.ndarray | None = None
    ) -> np.ndarray:
        """Total ``[f_x, f_z, M]`` on the whole aircraft (both halves), solver units."""
        return 2.0 * self.wall_face_loads(w, xi, xi_dot).sum(axis=(1, 2))

    def span_loading(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Spanwise stations ``y`` (solver lengths, wing layers' mid-planes) and the lift
        per unit span ``l(y)`` (solver units: ``rho c^2 L``), perpendicular to the free
        stream, at the reference position."""
        f = self.wall_face_loads(w)
        a = self.flow.alpha
        lift = -f[0] * np.sin(a) + f[1] * np.cos(a)
        y = self.mesh.y_stations / self.length
        width = np.diff(y)[: self.k_tip]
        return 0.5 * (y[:-1] + y[1:])[: self.k_tip], lift.sum(axis=0) / width

    def local_time_step(self, w: np.ndarray) -> np.ndarray:
        """Cell time step for CFL = 1: volume / (sum of face areas x (|u| + c))."""
        q = primitive(np.real(w), self.gamma)
        c = np.sqrt(self.gamma * q[4] / q[0])
        speed = np.sqrt(q[1] ** 2 + q[2] ** 2 + q[3] ** 2) + c
        ai, aj, ak = (self._faces[d].area for d in "ijk")
        surface = ai + np.roll(ai, -1, axis=0) + aj[:, 1:] + aj[:, :-1] + ak[..., 1:] + ak[..., :-1]
        return self.volume / (speed * surface)

    # -- sparsity -----------------------------------------------------------------
    def cell_pattern(self) -> sp.csr_matrix:
        """Cell-to-cell dependence of the residual (n_cells x n_cells, boolean): the
        :data:`CROSS3` stencil (periodic in ``i``) and, across the slit, cells
        ``(i, 0..1, k)`` on ``(ni - 1 - i, 0..1, k)``."""
        ni, nj, nk = self.ni, self.nj, self.nk
        ii, jj, kk = np.meshgrid(np.arange(ni), np.arange(nj), np.arange(nk), indexing="ij")
        rows, cols = [], []

        def flat(i, j, k):
            return (i * nj + j) * nk + k

        for a, b, c in CROSS3:
            ci, cj, ck = (ii + a) % ni, jj + b, kk + c
            ok = (cj >= 0) & (cj < nj) & (ck >= 0) & (ck < nk)
            rows.append(flat(ii[ok], jj[ok], kk[ok]))
            cols.append(flat(ci[ok], cj[ok], ck[ok]))
        i2, k2 = np.meshgrid(np.arange(ni), np.arange(self.k_tip, nk), indexing="ij")
        for jr in (0, 1):
            for jc in (0, 1):
                rows.append(flat(i2, jr, k2).ravel())
                cols.append(flat(self._mirror_i[i2], jc, k2).ravel())
        r = np.concatenate(rows)
        c = np.concatenate(cols)
        n = ni * nj * nk
        pattern = sp.csr_matrix((np.ones(r.size, dtype=bool), (r, c)), shape=(n, n))
        pattern.sum_duplicates()
        return pattern
