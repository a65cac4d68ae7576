"""Body-fitted structured O-grid around the UAV's longitudinal section.

The section is the NACA 0012 with the closed (sharp) trailing edge
(``-0.1036 x^4`` coefficient), chord 1, leading edge at (0, 0), trailing edge at
(1, 0), x aft and y up.  Cells are indexed ``(i, j)``: ``i`` runs around the
section (periodic), ``j`` outwards from the wall (``j = 0``) to the far field.

Refinement level ``l >= 1`` gives ``n_i = 16 * 2**l`` cells around and
``n_j = 10 * 2**l`` outwards (level 2: 64 x 40 cells, n_CFD = 10,240); each level
halves every cell of the previous one in both index directions, so the levels are
nested refinements of one mapping (clean mesh-convergence studies).

Points on the wall follow ``x = (1 + cos beta) / 2`` with beta uniform (clustered
at the leading and trailing edges).  Radially, the wall-distance of node ring
``k`` is ``d(s) = R (exp(b s) - 1) / (exp(b) - 1)`` with ``s = k / n_j``; grid lines
leave the wall along its normal and blend into rays from mid-chord spaced
uniformly in angle, so the outer
boundary lies at ``R`` chords or more from the section.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from rompc_core.euler.geometry import CellGeometry


@dataclass(frozen=True)
class MeshSpec:
    """Parameters of the O-grid.  Validated on construction."""

    level: int = 2
    farfield_chords: float = 25.0
    thickness: float = 0.12
    radial_stretch: float = 5.9

    def __post_init__(self) -> None:
        if not isinstance(self.level, (int, np.integer)) or isinstance(self.level, bool):
            msg = f"mesh.level must be an integer >= 1, got {self.level!r}"
            raise ValueError(msg)  # noqa: TRY004 (a configuration value error)
        if self.level < 1:
            raise ValueError(f"mesh.level must be an integer >= 1, got {self.level}")
        if self.level > 6:
            raise ValueError(f"mesh.level must be <= 6 (n_CFD ~ 2.6 million), got {self.level}")
        if not 20.0 <= self.farfield_chords <= 1000.0:
            raise ValueError(
                f"mesh.farfield_chords must be in [20, 1000] chords, got {self.farfield_chords}"
            )
        if not 0.0 < self.thickness <= 0.3:
            raise ValueError(f"mesh.thickness must be in (0, 0.3], got {self.thickness}")
        if not 0.5 <= self.radial_stretch <= 12.0:
            raise ValueError(f"mesh.radial_stretch must be in [0.5, 12], got {self.radial_stretch}")

    @property
    def ni(self) -> int:
        return 16 * 2**self.level

    @property
    def nj(self) -> int:
        return 10 * 2**self.level

    @property
    def n_cfd(self) -> int:
        return 4 * self.ni * self.nj


def naca_00xx_half_thickness(x: np.ndarray, thickness: float) -> np.ndarray:
    """Half thickness of the NACA 4-digit symmetric section with a closed trailing edge."""
    x = np.clip(x, 0.0, 1.0)
    return (
        5.0
        * thickness
        * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1036 * x**4)
    )


@dataclass(frozen=True)
class Mesh(CellGeometry):
    """The O-grid of ``spec``: its :class:`~rompc_core.euler.geometry.CellGeometry` in the
    body's reference position (chord units) and the spec it was generated from."""

    spec: MeshSpec

    @property
    def wall_nodes(self) -> np.ndarray:
        return self.nodes[:, 0, :]

    def min_farfield_distance(self) -> float:
        """Smallest distance (chords) from the far-field nodes to the section's nodes."""
        outer = self.nodes[:, -1, :]
        wall = self.nodes[:, 0, :]
        d = np.linalg.norm(outer[:, None, :] - wall[None, :, :], axis=-1)
        return float(d.min())


def _wall_points(ni: int, thickness: float) -> tuple[np.ndarray, np.ndarray]:
    """Wall nodes and their outward unit normals from the analytic parametrisation.

    ``x = (1 + cos beta)/2``, ``z = -+ y_t(x)`` (lower surface for beta in (0, pi)).  The
    normals come from the exact tangent, so every level samples the same mapping and
    the levels are nested.  At the sharp trailing edge the normal is the bisector (+x).
    """
    beta = 2.0 * np.pi * np.arange(ni) / ni
    x = 0.5 * (1.0 + np.cos(beta))
    side = np.where(beta < np.pi, -1.0, 1.0)
    y = side * naca_00xx_half_thickness(x, thickness)
    dx = -0.5 * np.sin(beta)
    # side * d(0.2969 sqrt x)/d beta with sqrt x = |cos(beta/2)|: the 1/sqrt(x) of the
    # nose cancels, and side * sign(cos(beta/2)) = -1 on both surfaces
    sqrt_term = 0.5 * 0.2969 * np.sin(0.5 * beta)
    poly = (-0.1260 - 2 * 0.3516 * x + 3 * 0.2843 * x**2 - 4 * 0.1036 * x**3) * dx
    dy = 5.0 * thickness * (sqrt_term + side * poly)
    normal = np.stack([dy, -dx], axis=-1)
    length = np.linalg.norm(normal, axis=-1)
    te = length < 1e-12
    normal[te] = (1.0, 0.0)
    normal[~te] /= length[~te, None]
    centre = np.array([0.5, 0.0])
    wall = np.stack([x, y], axis=-1)
    if np.sum(normal[~te] * (wall[~te] - centre)) < 0.0:
        normal[~te] = -normal[~te]
    return wall, normal


def coarser(spec: MeshSpec) -> MeshSpec:
    """The spec of the next coarser nested level."""
    return dataclasses.replace(spec, level=spec.level - 1)


def prolong(field: np.ndarray) -> np.ndarray:
    """Inject a cell field (..., ni, nj) of level l onto level l+1 (each cell -> 2 x 2)."""
    return np.repeat(np.repeat(field, 2, axis=-2), 2, axis=-1)


def build_mesh(spec: MeshSpec) -> Mesh:
    """Generate the O-grid of ``spec`` and its finite-volume geometry."""
    ni, nj = spec.ni, spec.nj
    wall, normal = _wall_points(ni, spec.thickness)
    centre = np.array([0.5, 0.0])
    beta = 2.0 * np.pi * np.arange(ni) / ni
    ray = np.stack([np.cos(beta), -np.sin(beta)], axis=-1)  # uniform in angle
    r_wall = np.linalg.norm(wall - centre, axis=-1)

    s = np.arange(nj + 1) / nj
    b = spec.radial_stretch
    dist = spec.farfield_chords * np.expm1(b * s) / np.expm1(b)
    blend = np.sqrt(dist / spec.farfield_chords)  # 0 at the wall, 1 at the far field
    along_normal = wall[:, None, :] + dist[None, :, None] * normal[:, None, :]
    along_ray = centre + (r_wall[:, None, None] + dist[None, :, None]) * ray[:, None, :]
    nodes = (1.0 - blend[None, :, None]) * along_normal + blend[None, :, None] * along_ray

    mesh = _geometry(spec, nodes)
    if mesh.area.min() <= 0.0:
        raise RuntimeError(f"mesh generation produced a folded cell (level {spec.level})")
    return mesh


def _geometry(spec: MeshSpec, nodes: np.ndarray) -> Mesh:
    nxt = np.roll(nodes, -1, axis=0)  # node (i+1, j)
    # Cell (i, j) has corners (i,j), (i+1,j), (i+1,j+1), (i,j+1).
    a, b_, c, d = nodes[:, :-1], nxt[:, :-1], nxt[:, 1:], nodes[:, 1:]
    area = 0.5 * (
        (c[..., 0] - a[..., 0]) * (d[..., 1] - b_[..., 1])
        - (d[..., 0] - b_[..., 0]) * (c[..., 1] - a[..., 1])
    )
    centroid = 0.25 * (a + b_ + c + d)

    t = nxt - nodes  # j-face tangent, node (i,j) -> (i+1,j)
    jlen = np.linalg.norm(t, axis=-1)
    jn = np.stack([-t[..., 1], t[..., 0]]) / jlen  # left normal: towards +j for ccw cells
    jmid = np.moveaxis(0.5 * (nodes + nxt), -1, 0)

    sv = nodes[:, 1:] - nodes[:, :-1]  # i-face tangent, node (i,j) -> (i,j+1)
    ilen = np.linalg.norm(sv, axis=-1)
    inrm = np.stack([sv[..., 1], -sv[..., 0]]) / ilen  # right normal: towards +i
    imid = np.moveaxis(0.5 * (nodes[:, 1:] + nodes[:, :-1]), -1, 0)
    cen = np.moveaxis(centroid, -1, 0)
    # distance of the centroids of cells j = 0, 1 from their wall face's line
    wall_distance = np.abs(
        (cen[0][:, :2] - jmid[0][:, :1]) * jn[0][:, :1]
        + (cen[1][:, :2] - jmid[1][:, :1]) * jn[1][:, :1]
    )
    return Mesh(
        spec=spec,
        nodes=nodes,
        area=area,
        centroid=cen,
        jface_normal=jn,
        jface_length=jlen,
        jface_mid=jmid,
        iface_normal=inrm,
        iface_length=ilen,
        iface_mid=imid,
        wall_distance=wall_distance,
    )
