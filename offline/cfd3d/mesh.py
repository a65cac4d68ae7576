"""Body-fitted O-H mesh around the flying wing's half span and its finite-volume metrics.

Issue 14, the geometry layer of a 3-D cell-centred ALE Euler model (no flow solver yet);
derivations, sizes and timings in docs/cfd.md section 19.

**Frame and wing.** That of :mod:`offline.wing3d.vehicle`: x aft from the apex, y to
starboard, z up, metres.  The wing is the straight-tapered *equivalent planform* of the
mAEWing2 (:func:`~offline.wing3d.vehicle.equivalent_planform`, the vortex lattice's wing:
same span, area and MAC position), flat (no camber, twist or dihedral), with the
symmetric NACA 4-digit section with the closed trailing edge (``-0.1036 x^4``; Abbott &
von Doenhoff, *Theory of Wing Sections*, 1959, sec. 6.4; Ladson et al., NASA TM 4741,
1996) whose thickness ratio ``t/c(y)`` is that of :class:`FlyingWing`'s four break
stations, linear in ``y`` between them (the equivalent keeps the span, so the stations
keep their ``y``: 18.3 % at the root to 10 % at the tip).  The tip is closed by an
elliptic cap *inside* the span: over the outer ``w`` (``cap_width`` tip chords) the
section's thickness is scaled by ``cos phi`` with ``y = y_tip - w + w sin phi``, so the
planform is exactly the trapezoid and the tip is rounded in front view.

**Topology: O-H.** Every station ``y_k`` carries an O-grid in the plane ``y = y_k`` (the
2-D O-grid of :mod:`offline.cfd.mesh`: ``i`` around the section, ``j`` outwards); the
stations are stacked along ``k`` (spanwise): ``nk_wing`` layers on the wing,
``nk_cap`` on the cap, ``nk_out`` beyond the tip to the far-field plane.  Beyond the
tip the section's thickness is zero: the O-grid's inner ring collapses onto the tip
chord, a *slit* of zero thickness, and the faces on the slit are interior faces between
cell ``(i, 0, k)`` and its mirror ``(ni - 1 - i, 0, k)`` (tag ``"cut"``).  No cell has
zero volume: the inner ring collapses, not a cell (every cell next to the slit still
has its ``j = 1`` face at a finite distance), and the cap closes the tip smoothly
instead of cutting the section off.  The price: at the slit's leading and trailing
edges the two cells that meet have straight-angle (180 degree) corners (zero corner
Jacobian; positive volume and face areas), as at the end of any zero-thickness cut.
An O-type section grid wraps the blunt (18 %) nose with
nodes clustered there and at the trailing edge, and needs no wake cut; a C-H grid would
resolve the wake better but needs a cut downstream of the trailing edge on every
station.  All ``k``-faces lie in the planes ``y = y_k`` (planar faces, a planar
symmetry plane ``y = 0``).

**Index conventions.** ``i`` runs from the trailing edge (``i = 0``) over the upper
surface to the leading edge (``i = ni/2``) and back along the lower surface (periodic);
``j`` from the wall (node ring 0) to the far field (``nj``); ``k`` from the symmetry
plane (``y = 0``) to the far-field plane.  ``(i, j, k)`` is right-handed, so every
cell has positive volume with the face area vectors pointing to ``+i, +j, +k``.
Arrays are component-first: nodes ``(3, ni, nj+1, nk+1)``, cell arrays
``(ni, nj, nk)`` and ``(3, ni, nj, nk)``, face arrays e.g. ``(3, ni, nj+1, nk)`` for the
``j``-faces.

**Far field.** The far-field nodes lie on the cylinder of radius ``R`` (``farfield_mac``
times the vehicle's MAC) about the spanwise axis through the planform's mid-x, and on
the plane ``y = b/2 + R``.

**Metrics** (Kordulla & Vinokur, AIAA J. 21(6), 1983; Blazek, *Computational Fluid
Dynamics: Principles and Applications*, 3rd ed., 2015, ch. 5): face area vector ``S = (c - a) x (d - b) / 2`` of
corners ``a, b, c, d`` in cyclic order, exact for the bilinear face whatever its warp;
face centre the vertex average ``xf``; cell volume
``V = sum_d e_d . (S_d+ + S_d-) / 6`` with ``e_d`` the mean of the cell's four edge
vectors in direction ``d``, which equals ``(1/3) sum_f (xf - xc) . S_f`` (divergence
theorem; exact for the trilinear hexahedron with bilinear faces) computed from edge
differences, so roundoff does not grow with the distance from the origin.  Face moment
``M = int (x - xf) x n dA = -(1/6) sum_edges (|P|^2 + P.Q + |Q|^2)(Q - P)`` (positions
relative to ``xf``; Stokes' theorem with ``phi = |x|^2 / 2``): a rigid motion's exact
volume flux through a warped face is ``v(xf) . S + omega . M`` (Thomas & Lombard, AIAA
J. 17(10), 1979, the geometric conservation law).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from offline.wing3d.vehicle import FlyingWing, equivalent_planform
from rompc_core.euler.geometry3d import ARRAYS as GEOMETRY_ARRAYS
from rompc_core.euler.geometry3d import CellGeometry3D

#: NACA 4-digit thickness coefficients with the closed trailing edge (times 5 t)
NACA_COEFFICIENTS = (0.2969, -0.1260, -0.3516, 0.2843, -0.1036)
#: finest level: 128 x 64 x 128 = 1,048,576 cells, n_CFD = 5,242,880
MAX_LEVEL = 4
#: cells of level 0: around, outwards, spanwise on the wing, on the cap, beyond the tip
BASE_CELLS = (8, 4, 4, 1, 3)
#: radial cells of level 1, the level ``wall_spacing`` refers to
_NJ_WALL_SPACING = 8

Direction = Literal["i", "j", "k"]


@dataclass(frozen=True)
class Mesh3DSpec:
    """Parameters of the O-H mesh; level ``l`` has ``2**l`` times the level-0 cells per
    direction (:data:`BASE_CELLS`).  Validated on construction.

    ``farfield_mac``: radius of the far-field cylinder and distance of the far-field plane
    beyond the tip, in MACs of the vehicle; ``wall_spacing``: height of the first cell at
    the wall on level 1, in local chords (the radial stretching follows from it and from
    the far-field distance; it halves, nearly, with every level); ``cap_width``: spanwise
    width of the elliptic tip cap in tip chords; ``outer_cells``: cell layers added
    *outside* that far field, counted on level 1 (level ``l`` adds ``outer_cells
    2**(l-1)``; an odd count needs ``level >= 1``), radially as concentric circles and
    spanwise as stations beyond the far-field plane, each continuing its direction's last
    spacing at its last stretching ratio (:func:`_extend_outwards`).  Every node of the
    mesh without them stays where it was, to the bit: a far-field study that changes the
    domain and nothing near the wing (docs/cfd.md section 20.4).
    """

    level: int = 1
    farfield_mac: float = 20.0
    wall_spacing: float = 0.04
    cap_width: float = 0.25
    outer_cells: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.level, (int, np.integer)) or isinstance(self.level, bool):
            msg = f"mesh3d.level must be an integer in [0, {MAX_LEVEL}], got {self.level!r}"
            raise ValueError(msg)  # noqa: TRY004 (a configuration value error)
        if not 0 <= self.level <= MAX_LEVEL:
            raise ValueError(f"mesh3d.level must be in [0, {MAX_LEVEL}], got {self.level}")
        if not 10.0 <= self.farfield_mac <= 1000.0:
            raise ValueError(
                f"mesh3d.farfield_mac must be in [10, 1000] MAC, got {self.farfield_mac}"
            )
        if not 0.0 < self.wall_spacing <= 0.2:
            raise ValueError(f"mesh3d.wall_spacing must be in (0, 0.2], got {self.wall_spacing}")
        if not 0.0 < self.cap_width <= 0.5:
            raise ValueError(f"mesh3d.cap_width must be in (0, 0.5], got {self.cap_width}")
        m = self.outer_cells
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 0 <= m <= 8:
            raise ValueError(f"mesh3d.outer_cells must be an integer in [0, 8], got {m!r}")
        if (m * 2**self.level) % 2:
            raise ValueError(
                f"mesh3d.outer_cells must be even on level 0 (counted on level 1), got {m}"
            )

    @property
    def ni(self) -> int:
        return BASE_CELLS[0] * 2**self.level

    @property
    def added_cells(self) -> int:
        """Cells that ``outer_cells`` adds on this level, radially and beyond the tip."""
        return self.outer_cells * 2**self.level // 2

    @property
    def nj(self) -> int:
        return BASE_CELLS[1] * 2**self.level + self.added_cells

    @property
    def base(self) -> Mesh3DSpec:
        """This spec without the outer cells: the mesh that this one extends."""
        return dataclasses.replace(self, outer_cells=0)

    @property
    def nk_wing(self) -> int:
        return BASE_CELLS[2] * 2**self.level

    @property
    def nk_cap(self) -> int:
        return BASE_CELLS[3] * 2**self.level

    @property
    def nk_out(self) -> int:
        return BASE_CELLS[4] * 2**self.level + self.added_cells

    @property
    def nk(self) -> int:
        return self.nk_wing + self.nk_cap + self.nk_out

    @property
    def n_cells(self) -> int:
        return self.ni * self.nj * self.nk

    @property
    def n_cfd(self) -> int:
        """Fluid unknowns: 5 conserved variables per cell."""
        return 5 * self.n_cells


@dataclass(frozen=True)
class HalfWing:
    """The meshed right half wing: trapezoid, ``t/c`` stations and tip cap (m)."""

    semispan: float
    root_chord: float
    tip_chord: float
    tan_sweep: float  # leading edge
    thickness_y: tuple[float, ...]
    thickness: tuple[float, ...]
    cap_width: float
    mac: float  # the vehicle's MAC: the far field's unit

    @classmethod
    def equivalent(cls, wing: FlyingWing | None = None, cap_width: float = 0.25) -> HalfWing:
        """The equivalent planform of ``wing`` with its ``t/c`` stations; cap in tip chords."""
        wing = FlyingWing() if wing is None else wing
        plan = equivalent_planform(wing)
        return cls(
            semispan=plan.semispan,
            root_chord=plan.root_chord,
            tip_chord=plan.tip_chord,
            tan_sweep=math.tan(math.radians(plan.le_sweep_deg)),
            thickness_y=tuple(s.y for s in wing.stations),
            thickness=tuple(s.thickness for s in wing.stations),
            cap_width=cap_width * plan.tip_chord,
            mac=wing.mac,
        )

    @property
    def cap_start(self) -> float:
        return self.semispan - self.cap_width

    def chord(self, y: np.ndarray) -> np.ndarray:
        """Chord at ``y`` (m); the tip chord beyond the tip (the slit)."""
        eta = np.clip(np.asarray(y, dtype=float) / self.semispan, 0.0, 1.0)
        return self.root_chord + (self.tip_chord - self.root_chord) * eta

    def x_le(self, y: np.ndarray) -> np.ndarray:
        """Leading-edge x at ``y`` (m); the tip's beyond the tip."""
        return np.clip(np.asarray(y, dtype=float), 0.0, self.semispan) * self.tan_sweep

    def thickness_ratio(self, y: np.ndarray) -> np.ndarray:
        """``t/c`` at ``y``, linear between the stations; the tip's beyond the tip."""
        return np.interp(np.asarray(y, dtype=float), self.thickness_y, self.thickness)

    @property
    def x_range(self) -> tuple[float, float]:
        """Streamwise extent of the planform (apex to the aftmost trailing edge)."""
        tip_te = self.semispan * self.tan_sweep + self.tip_chord
        return 0.0, max(self.root_chord, tip_te)


@dataclass(frozen=True)
class FaceSet:
    """Faces of one index direction on one node plane (``j`` or ``k``) with a tag.

    ``index`` (three int arrays) addresses the direction's face arrays, ``cell`` the
    fluid cell each face bounds; ``outward`` (+1 or -1) turns the stored area vector into
    the cell's outward one.  For the ``"cut"`` faces (the slit beyond the tip) ``partner``
    is the cell on the other side, whose own face on the slit is this one reversed.
    """

    tag: str
    direction: Direction
    plane: int
    index: tuple[np.ndarray, np.ndarray, np.ndarray]
    cell: tuple[np.ndarray, np.ndarray, np.ndarray]
    outward: float
    partner: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def size(self) -> int:
        return int(self.index[0].size)


@dataclass(frozen=True)
class Mesh3D:
    """The O-H mesh of ``spec`` around ``wing`` and its cell-centred finite-volume metrics.

    ``nodes`` (3, ni, nj+1, nk+1); ``volume`` (ni, nj, nk); ``centre`` (3, ni, nj, nk) the
    vertex averages; per direction ``d`` in ``i, j, k`` the face area vectors
    ``{d}face_area`` (towards +d), centres ``{d}face_centre`` and moments
    ``{d}face_moment`` (module doc): ``i``-faces (3, ni, nj, nk), face ``i`` between cells
    ``i-1`` and ``i`` (periodic); ``j``-faces (3, ni, nj+1, nk); ``k``-faces
    (3, ni, nj, nk+1).  ``y_stations`` (nk+1) are the stations' ``y``.
    """

    spec: Mesh3DSpec
    wing: HalfWing
    y_stations: np.ndarray
    nodes: np.ndarray
    volume: np.ndarray
    centre: np.ndarray
    iface_area: np.ndarray
    iface_centre: np.ndarray
    iface_moment: np.ndarray
    jface_area: np.ndarray
    jface_centre: np.ndarray
    jface_moment: np.ndarray
    kface_area: np.ndarray
    kface_centre: np.ndarray
    kface_moment: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        ni, nj, nk = self.volume.shape
        return int(ni), int(nj), int(nk)

    @property
    def n_cells(self) -> int:
        return int(self.volume.size)

    @property
    def n_cfd(self) -> int:
        return 5 * self.n_cells

    @property
    def k_tip(self) -> int:
        """Number of cell layers with a wall face (wing and cap); the slit beyond."""
        return self.spec.nk_wing + self.spec.nk_cap

    @property
    def mac(self) -> float:
        """The wing's mean aerodynamic chord (m): the solver's unit of length."""
        return float(self.wing.mac)

    def geometry(self) -> CellGeometry3D:
        """What the residual reads of this mesh, without the generator
        (:class:`rompc_core.euler.geometry3d.CellGeometry3D`; the nonlinear aircraft's file)."""
        arrays = {name: getattr(self, name) for name in GEOMETRY_ARRAYS}
        return CellGeometry3D(**arrays, k_tip=self.k_tip, mac=self.mac)

    @property
    def farfield_radius(self) -> float:
        """Radius of the far-field cylinder (m): ``farfield_mac`` MACs, more with
        ``outer_cells``."""
        ring = self.nodes[:, :, -1, 0]
        return float(np.mean(np.hypot(ring[0] - 0.5 * sum(self.wing.x_range), ring[2])))

    @property
    def nbytes(self) -> int:
        """Memory held by the mesh's arrays."""
        return sum(
            getattr(self, f.name).nbytes
            for f in dataclasses.fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        )

    def face_sum(self, fi: np.ndarray, fj: np.ndarray, fk: np.ndarray) -> np.ndarray:
        """Sum over each cell's faces of face quantities taken outward (``(..., faces)``
        arrays of the three directions oriented +d): the discrete divergence."""
        return (
            np.roll(fi, -1, axis=-3)
            - fi
            + fj[..., 1:, :]
            - fj[..., :-1, :]
            + fk[..., 1:]
            - fk[..., :-1]
        )

    def closure(self) -> np.ndarray:
        """Sum of each cell's outward face area vectors (3, ni, nj, nk): zero for closed cells."""
        return self.face_sum(self.iface_area, self.jface_area, self.kface_area)

    def cell_surface_area(self) -> np.ndarray:
        """Sum of the magnitudes of each cell's six face area vectors (ni, nj, nk)."""
        ai, aj, ak = (np.linalg.norm(a, axis=0) for a in self.face_areas)
        return ai + np.roll(ai, -1, axis=0) + aj[:, 1:] + aj[:, :-1] + ak[..., 1:] + ak[..., :-1]

    @property
    def face_areas(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.iface_area, self.jface_area, self.kface_area

    @property
    def face_centres(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.iface_centre, self.jface_centre, self.kface_centre

    @property
    def face_moments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.iface_moment, self.jface_moment, self.kface_moment

    def boundaries(self) -> dict[str, tuple[FaceSet, ...]]:
        """Tagged face sets: ``wall`` (wing and cap), ``symmetry`` (y = 0), ``farfield``
        (cylinder and end plane) and the interior ``cut`` (the slit beyond the tip)."""
        ni, nj, nk = self.shape
        kt = self.k_tip
        i2, k2 = np.meshgrid(np.arange(ni), np.arange(nk), indexing="ij")
        i3, j3 = np.meshgrid(np.arange(ni), np.arange(nj), indexing="ij")

        def jset(tag: str, plane: int, ks: slice, outward: float) -> FaceSet:
            i, k = i2[:, ks].ravel(), k2[:, ks].ravel()
            j = np.full_like(i, plane)
            cell_j = np.full_like(i, min(plane, nj - 1))
            partner = (ni - 1 - i, cell_j, k) if tag == "cut" else None
            return FaceSet(tag, "j", plane, (i, j, k), (i, cell_j, k), outward, partner)

        def kset(tag: str, plane: int, outward: float) -> FaceSet:
            i, j = i3.ravel(), j3.ravel()
            k, cell_k = np.full_like(i, plane), np.full_like(i, min(plane, nk - 1))
            return FaceSet(tag, "k", plane, (i, j, k), (i, j, cell_k), outward)

        return {
            "wall": (jset("wall", 0, slice(0, kt), -1.0),),
            "symmetry": (kset("symmetry", 0, -1.0),),
            "farfield": (jset("farfield", nj, slice(0, nk), 1.0), kset("farfield", nk, 1.0)),
            "cut": (jset("cut", 0, slice(kt, nk), -1.0),),
        }

    def min_farfield_distance(self) -> float:
        """Smallest distance (m) from a far-field node to a wall node."""
        from scipy.spatial import cKDTree

        wall = self.nodes[:, :, 0, : self.k_tip + 1].reshape(3, -1).T
        outer = np.concatenate(
            [self.nodes[:, :, -1, :].reshape(3, -1), self.nodes[..., -1].reshape(3, -1)], axis=1
        ).T
        distance, _ = cKDTree(wall).query(outer)
        return float(distance.min())


# ---- generation -------------------------------------------------------------------------


def build_mesh3d(spec: Mesh3DSpec | None = None, wing: FlyingWing | None = None) -> Mesh3D:
    """Generate the O-H mesh of ``spec`` around ``wing``'s equivalent half wing."""
    spec = Mesh3DSpec() if spec is None else spec
    half = HalfWing.equivalent(wing, spec.cap_width)
    y, tau = _span_stations(spec.base, half)
    nodes = _nodes(spec.base, half, y, tau)
    if spec.added_cells:
        nodes, y = _extend_outwards(nodes, y, spec.added_cells, 0.5 * sum(half.x_range))
    mesh = Mesh3D(spec=spec, wing=half, y_stations=y, nodes=nodes, **hex_geometry(nodes))
    if mesh.volume.min() <= 0.0:
        raise RuntimeError(f"mesh generation produced a folded cell (level {spec.level})")
    return mesh


def _bisect(
    fun: Callable[[np.ndarray], np.ndarray], target: np.ndarray, lo: float, hi: float
) -> np.ndarray:
    """Root of the decreasing ``fun(b) = target`` in ``[lo, hi]`` (vectorised bisection)."""
    a = np.full_like(target, lo)
    b = np.full_like(target, hi)
    for _ in range(80):
        mid = 0.5 * (a + b)
        above = fun(mid) > target
        a = np.where(above, mid, a)
        b = np.where(above, b, mid)
    return 0.5 * (a + b)


def _extend_outwards(
    nodes: np.ndarray, y: np.ndarray, added: int, x_ff: float
) -> tuple[np.ndarray, np.ndarray]:
    """``nodes`` and stations ``y`` with ``added`` rings and stations beyond the far field.

    Ring ``nj + n`` is the circle about the far-field axis ``(x_ff, 0)`` through the last
    ring's rays at radius ``R + d q (q^n - 1) / (q - 1)``, ``d`` the last ring spacing and
    ``q`` the ratio of the last two (their means over the section and the stations);
    station ``nk + n`` continues the last station's spacing likewise and carries the
    last station's section grid (beyond the tip every station's is the same).
    """
    dx, dz = nodes[0] - x_ff, nodes[2]
    radius = np.hypot(dx, dz)  # (ni, nj + 1, nk + 1); the last ring is the far field
    r_ff = radius[:, -1]
    d_last = float(np.mean(r_ff - radius[:, -2]))
    q = d_last / float(np.mean(radius[:, -2] - radius[:, -3]))
    n = np.arange(1, added + 1)
    rings = r_ff[:, None, :] + d_last * q * (q**n - 1.0)[None, :, None] / (q - 1.0)
    ex, ez = dx[:, -1] / r_ff, dz[:, -1] / r_ff
    new_x = x_ff + rings * ex[:, None, :]
    new_z = rings * ez[:, None, :]
    new_y = np.broadcast_to(y[None, None, :], new_x.shape)
    nodes = np.concatenate([nodes, np.stack([new_x, new_y, new_z])], axis=2)
    dy, qy = y[-1] - y[-2], (y[-1] - y[-2]) / (y[-2] - y[-3])
    y_new = y[-1] + dy * qy * (qy**n - 1.0) / (qy - 1.0)
    last = nodes[..., -1:]
    planes = np.repeat(last, added, axis=-1)
    planes[1] = y_new[None, None, :]
    return np.concatenate([nodes, planes], axis=-1), np.concatenate([y, y_new])


def _span_stations(spec: Mesh3DSpec, half: HalfWing) -> tuple[np.ndarray, np.ndarray]:
    """:func:`span_stations` of ``spec``'s counts and far field."""
    radius = spec.farfield_mac * half.mac
    return span_stations(half, spec.nk_wing, spec.nk_cap, spec.nk_out, radius)


def span_stations(
    half: HalfWing, nk_wing: int, nk_cap: int, nk_out: int, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Stations ``y_k`` and the cap's thickness factor ``tau_k`` (1 on the wing, 0 beyond):
    ``nk_wing`` layers on the wing, ``nk_cap`` on the cap, ``nk_out`` to ``y_tip + radius``.

    Wing: ``y = y_c ((1 - a) s + a sin(pi s / 2))``, tip-clustered, with ``1 - a = 2 pi w /
    y_c`` so that its last spacing meets the cap's first (``~ w pi / (2 nk_cap)``).  Cap:
    ``phi`` uniform.  Beyond the tip: ``y = y_tip + R (cosh(b s) - 1) / (cosh b - 1)``,
    whose first spacing (``~ R b^2 / (2 (cosh b - 1) nk_out^2)``) meets the cap's last
    (``~ w pi^2 / (8 nk_cap^2)``).  Every piece samples one mapping at ``s = k / n``, so
    level ``l`` is every second station of level ``l + 1``.
    """
    nw, nc, nt = nk_wing, nk_cap, nk_out
    w, yc = half.cap_width, half.cap_start
    a = 1.0 - min(1.0, 2.0 * math.pi * w / yc)
    s = np.arange(nw + 1) / nw
    y_wing = yc * ((1.0 - a) * s + a * np.sin(0.5 * np.pi * s))
    phi = 0.5 * np.pi * (np.arange(1, nc + 1) / nc)
    y_cap = yc + w * np.sin(phi)
    tau_cap = np.cos(phi)
    y_cap[-1], tau_cap[-1] = half.semispan, 0.0
    target = np.array([(math.pi**2 / 8.0) * (w / radius) * (nt / nc) ** 2])
    b = float(_bisect(lambda q: 0.5 * q * q / (np.cosh(q) - 1.0), target, 1e-3, 60.0)[0])
    s_out = np.arange(1, nt + 1) / nt
    y_out = half.semispan + radius * (np.cosh(b * s_out) - 1.0) / (math.cosh(b) - 1.0)
    y = np.concatenate([y_wing, y_cap, y_out])
    tau = np.concatenate([np.ones(nw + 1), tau_cap, np.zeros(nt)])
    return y, tau


def section_ring(ni: int) -> tuple[np.ndarray, ...]:
    """Unit section around the ring: ``x`` (chord fraction), signed half thickness per unit
    ``t`` ``z``, its tangent ``(dx, dz)`` per ``d beta`` and the ray direction
    ``(cos beta, sin beta)``.

    ``x = (1 + cos beta) / 2``, ``beta = 2 pi i / ni`` on the upper surface (``i <= ni/2``,
    ``sqrt x = cos(beta / 2)``, smooth through the nose); the lower surface is its mirror
    image, built by copying so that node ``i`` and ``ni - i`` share ``x`` to the bit.
    """
    half_ni = ni // 2
    beta = 2.0 * np.pi * np.arange(half_ni + 1) / ni
    x = 0.5 * (1.0 + np.cos(beta))
    root = np.cos(0.5 * beta)
    root[-1] = 0.0
    c0, c1, c2, c3, c4 = NACA_COEFFICIENTS
    z = 5.0 * (c0 * root + c1 * x + c2 * x**2 + c3 * x**3 + c4 * x**4)
    dx = -0.5 * np.sin(beta)
    slope = c1 + 2.0 * c2 * x + 3.0 * c3 * x**2 + 4.0 * c4 * x**3  # d(polynomial)/dx
    dz = 5.0 * (-0.5 * c0 * np.sin(0.5 * beta) + slope * dx)
    z[0] = z[-1] = 0.0
    mirror = np.arange(half_ni - 1, 0, -1)
    x_ring = np.concatenate([x, x[mirror]])
    z_ring = np.concatenate([z, -z[mirror]])
    # the mirror image reverses the direction of travel: (dx, dz) -> (-dx, dz)
    dx_ring = np.concatenate([dx, -dx[mirror]])
    dz_ring = np.concatenate([dz, dz[mirror]])
    ray_x = np.concatenate([np.cos(beta), np.cos(beta[mirror])])
    ray_z = np.concatenate([np.sin(beta), -np.sin(beta[mirror])])
    return x_ring, z_ring, dx_ring, dz_ring, ray_x, ray_z


def _nodes(spec: Mesh3DSpec, half: HalfWing, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Node coordinates (3, ni, nj+1, nk+1), vectorised over all nodes.

    Per station: wall nodes ``W`` on the scaled section; grid lines leave the wall along
    the section's normal (in the station plane) and blend into rays of uniform angle
    from a centre that moves from mid-chord to the far-field axis:
    ``X = (1 - sigma) (W + D f N) + sigma (C(s) + (rho_w + D f) e)`` with
    ``f = (e^{b s} - 1) / (e^b - 1)``, ``sigma = sqrt f``, ``rho_w = |W - C_k|``,
    ``D = R - rho_w``, ``C(s) = C_k + sigma (C_ff - C_k)``; the stretching ``b`` of each
    station makes the first cell of level 1 ``wall_spacing`` local chords high.
    """
    ni, nj = spec.ni, spec.nj
    radius = spec.farfield_mac * half.mac
    xs, zs, dxs, dzs, ray_x, ray_z = section_ring(ni)
    chord, x_le, t = half.chord(y), half.x_le(y), half.thickness_ratio(y)

    wx = x_le[None, :] + chord[None, :] * xs[:, None]  # (ni, nk+1)
    wz = (tau * chord * t)[None, :] * zs[:, None]
    # outward normal of the unscaled local section (defined on the slit too)
    nx = t[None, :] * dzs[:, None]
    nz = -np.broadcast_to(dxs[:, None], nx.shape)
    length = np.hypot(nx, nz)
    te = length < 1e-14
    nx = np.where(te, 1.0, nx / np.where(te, 1.0, length))
    nz = np.where(te, 0.0, nz / np.where(te, 1.0, length))

    cx = x_le + 0.5 * chord  # (nk+1,) local mid-chord, z = 0
    x_ff = 0.5 * sum(half.x_range)
    rho = np.hypot(wx - cx[None, :], wz)
    depth = radius - rho  # (ni, nk+1)

    target = spec.wall_spacing * chord / radius
    n_ref = _NJ_WALL_SPACING
    b = _bisect(lambda q: np.expm1(q / n_ref) / np.expm1(q), target, 1e-6, 200.0)  # (nk+1,)
    s = np.arange(nj + 1) / nj
    f = np.expm1(b[None, :] * s[:, None]) / np.expm1(b)[None, :]  # (nj+1, nk+1)
    f[-1] = 1.0
    sigma = np.sqrt(f)[None]  # (1, nj+1, nk+1)
    df = depth[:, None, :] * f[None]  # (ni, nj+1, nk+1)
    ex, ez = ray_x[:, None, None], ray_z[:, None, None]
    ray_r = rho[:, None, :] + df
    centre_x = cx[None, None, :] + sigma * (x_ff - cx[None, None, :])
    x = (1.0 - sigma) * (wx[:, None, :] + df * nx[:, None, :]) + sigma * (centre_x + ray_r * ex)
    z = (1.0 - sigma) * (wz[:, None, :] + df * nz[:, None, :]) + sigma * (ray_r * ez)
    x[:, 0], z[:, 0] = wx, wz
    x[:, -1], z[:, -1] = x_ff + radius * ex[:, 0], radius * ez[:, 0]
    yy = np.broadcast_to(y[None, None, :], x.shape)
    return np.stack([x, yy, z])


# ---- metrics ----------------------------------------------------------------------------


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack(
        [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    )


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def quad_metrics(
    a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area vector, vertex-average centre and moment of bilinear faces ``a b c d`` (3, ...).

    ``S = (c - a) x (d - b) / 2`` (right-hand rule over ``a -> b -> c -> d``);
    ``M = int (x - xf) x n dA = -(1/6) sum_edges (|P|^2 + P.Q + |Q|^2) (Q - P)``.
    """
    area = 0.5 * _cross(c - a, d - b)
    centre = 0.25 * (a + b + c + d)
    rel = [p - centre for p in (a, b, c, d)]
    sq = [_dot(p, p) for p in rel]
    moment = np.zeros_like(area)
    for m in range(4):
        p, q = rel[m], rel[(m + 1) % 4]
        moment -= (sq[m] + _dot(p, q) + sq[(m + 1) % 4]) * (q - p)
    moment /= 6.0
    return area, centre, moment


def hex_geometry(nodes: np.ndarray) -> dict[str, np.ndarray]:
    """Cell-centred metrics of the periodic-in-``i`` hexahedral grid ``nodes`` (3, ni, nj+1, nk+1).

    Returns the :class:`Mesh3D` metric arrays by field name (module doc for the formulas).
    """
    xp = np.concatenate([nodes, nodes[:, :1]], axis=1)  # node plane ni = plane 0
    out: dict[str, np.ndarray] = {}
    # i-faces on node planes i = 0..ni-1, corners in (j, k): (j,k) (j+1,k) (j+1,k+1) (j,k+1)
    n = nodes
    faces = {
        "i": (n[:, :, :-1, :-1], n[:, :, 1:, :-1], n[:, :, 1:, 1:], n[:, :, :-1, 1:]),
        # j-faces, corners in (k, i): (i,k) (i,k+1) (i+1,k+1) (i+1,k)
        "j": (xp[:, :-1, :, :-1], xp[:, :-1, :, 1:], xp[:, 1:, :, 1:], xp[:, 1:, :, :-1]),
        # k-faces, corners in (i, j): (i,j) (i+1,j) (i+1,j+1) (i,j+1)
        "k": (xp[:, :-1, :-1, :], xp[:, 1:, :-1, :], xp[:, 1:, 1:, :], xp[:, :-1, 1:, :]),
    }
    for name, corners in faces.items():
        area, centre, moment = quad_metrics(*corners)
        out[f"{name}face_area"], out[f"{name}face_centre"] = area, centre
        out[f"{name}face_moment"] = moment
    del faces

    def mean4(e: np.ndarray, ax1: int, ax2: int) -> np.ndarray:
        lo1, hi1 = [slice(None)] * 4, [slice(None)] * 4
        lo1[ax1], hi1[ax1] = slice(None, -1), slice(1, None)
        s = e[tuple(lo1)] + e[tuple(hi1)]
        lo2, hi2 = [slice(None)] * 4, [slice(None)] * 4
        lo2[ax2], hi2[ax2] = slice(None, -1), slice(1, None)
        return 0.25 * (s[tuple(lo2)] + s[tuple(hi2)])

    si, sj, sk = out["iface_area"], out["jface_area"], out["kface_area"]
    e_i = mean4(xp[:, 1:] - xp[:, :-1], 2, 3)
    volume = _dot(e_i, si + np.roll(si, -1, axis=1))
    del e_i
    e_j = mean4(xp[:, :, 1:] - xp[:, :, :-1], 1, 3)
    volume += _dot(e_j, sj[:, :, :-1] + sj[:, :, 1:])
    del e_j
    e_k = mean4(xp[..., 1:] - xp[..., :-1], 1, 2)
    volume += _dot(e_k, sk[..., :-1] + sk[..., 1:])
    del e_k
    out["volume"] = volume / 6.0
    corners = xp[:, :-1] + xp[:, 1:]
    corners = corners[:, :, :-1] + corners[:, :, 1:]
    out["centre"] = 0.125 * (corners[..., :-1] + corners[..., 1:])
    return out


def mesh_from_nodes(mesh: Mesh3D, nodes: np.ndarray) -> Mesh3D:
    """``mesh`` with new node coordinates and its metrics recomputed from them."""
    return dataclasses.replace(mesh, nodes=nodes, **hex_geometry(nodes))


# ---- rigid motion -----------------------------------------------------------------------


@dataclass(frozen=True)
class RigidMotion:
    """Longitudinal rigid motion: pitch ``theta`` (rad, nose-up) about ``(centre_x, centre_z)``
    and translation ``(dx, dz)`` (m), with their rates (rad/s, m/s).

    ``X -> c + p + Rot(theta) (X - c)`` with ``Rot = [[cos, 0, sin], [0, 1, 0],
    [-sin, 0, cos]]``, the rotation by ``theta`` about +y (the nose, at -x, rises; the
    2-D :mod:`rompc_core.euler.motion` in the x-z plane); velocity
    ``p_dot + omega x (X' - c - p)`` with ``omega = (0, theta_dot, 0)``.  The symmetry plane
    ``y = 0`` stays in place.
    """

    theta: float = 0.0
    dx: float = 0.0
    dz: float = 0.0
    theta_dot: float = 0.0
    dx_dot: float = 0.0
    dz_dot: float = 0.0
    centre_x: float = 0.0
    centre_z: float = 0.0

    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])

    @property
    def omega(self) -> np.ndarray:
        return np.array([0.0, self.theta_dot, 0.0])

    def _centre(self, moved: bool) -> np.ndarray:
        shift = (self.dx, 0.0, self.dz) if moved else (0.0, 0.0, 0.0)
        return np.array([self.centre_x, 0.0, self.centre_z]) + np.array(shift)

    def rotate(self, vectors: np.ndarray) -> np.ndarray:
        """``Rot(theta)`` applied to (3, ...) vectors (area vectors, moments)."""
        return np.tensordot(self.rotation(), vectors, axes=1)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Positions of reference points (3, ...) after the motion."""
        shape = (3,) + (1,) * (points.ndim - 1)
        rel = points - self._centre(False).reshape(shape)
        return self.rotate(rel) + self._centre(True).reshape(shape)

    def velocity(self, moved_points: np.ndarray) -> np.ndarray:
        """Velocity (3, ...) of the material points now at ``moved_points``."""
        shape = (3,) + (1,) * (moved_points.ndim - 1)
        arm = moved_points - self._centre(True).reshape(shape)
        rate = np.array([self.dx_dot, 0.0, self.dz_dot]).reshape(shape)
        return rate + self.theta_dot * np.stack([arm[2], np.zeros_like(arm[1]), -arm[0]])


def moved_mesh(mesh: Mesh3D, motion: RigidMotion) -> Mesh3D:
    """The reference ``mesh`` moved rigidly: nodes and centres moved, area vectors and
    moments rotated, volumes the same (the GCL-consistent metrics of a rigid motion)."""
    updates: dict[str, np.ndarray] = {
        "nodes": motion.apply(mesh.nodes),
        "centre": motion.apply(mesh.centre),
    }
    for d in "ijk":
        updates[f"{d}face_area"] = motion.rotate(getattr(mesh, f"{d}face_area"))
        updates[f"{d}face_moment"] = motion.rotate(getattr(mesh, f"{d}face_moment"))
        updates[f"{d}face_centre"] = motion.apply(getattr(mesh, f"{d}face_centre"))
    return dataclasses.replace(mesh, **updates)


def face_velocities(mesh: Mesh3D, motion: RigidMotion) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grid velocity (3, ...) at the face centres of the moved ``mesh``, per direction."""
    ci, cj, ck = mesh.face_centres
    return motion.velocity(ci), motion.velocity(cj), motion.velocity(ck)


def face_volume_fluxes(
    mesh: Mesh3D, motion: RigidMotion
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ``int v . n dA`` of the rigid motion over each face of the moved ``mesh``:
    ``v(xf) . S + omega . M``, what the ALE flux subtracts (``w int v . n dA``)."""
    omega = motion.omega

    def flux(area: np.ndarray, centre: np.ndarray, moment: np.ndarray) -> np.ndarray:
        return _dot(motion.velocity(centre), area) + np.tensordot(omega, moment, axes=1)

    (si, sj, sk), (ci, cj, ck) = mesh.face_areas, mesh.face_centres
    mi, mj, mk = mesh.face_moments
    return flux(si, ci, mi), flux(sj, cj, mj), flux(sk, ck, mk)


# ---- sizes and timings ------------------------------------------------------------------


def _time_level(level: int) -> None:
    start = time.perf_counter()
    mesh = build_mesh3d(Mesh3DSpec(level=level))
    seconds = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    ni, nj, nk = mesh.shape
    print(
        f"| {level} | {ni} x {nj} x {nk} | {mesh.n_cells:,} | {mesh.n_cfd:,} | {seconds:.3f} "
        f"| {mesh.nbytes / 2**20:.0f} | {peak:.0f} |"
    )


def main(argv: list[str] | None = None) -> None:
    """Print the level table (each level built in a fresh interpreter for its peak memory)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("levels", nargs="*", type=int, default=list(range(MAX_LEVEL + 1)))
    parser.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        _time_level(args.levels[0])
        return
    print("| level | ni x nj x nk | cells | n_CFD | build s | arrays MiB | peak RSS MiB |")
    print("|---|---|---|---|---|---|---|")
    for level in args.levels:
        subprocess.run(
            [sys.executable, "-m", "offline.cfd3d.mesh", "--one", str(level)], check=True
        )


if __name__ == "__main__":
    main()
