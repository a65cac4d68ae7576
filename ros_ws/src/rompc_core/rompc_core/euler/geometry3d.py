"""Finite-volume geometry of the 3-D O-H half-span mesh in the body's reference position.

What the 3-D residual (:mod:`rompc_core.euler.residual3d`) reads of a mesh, in metres:
node positions, cell volumes and centres, and per face direction the area vectors,
centres and moments (docs/cfd.md section 19).  The mesh generator
(:mod:`offline.cfd3d.mesh`) builds it; the nonlinear aircraft's file stores its arrays
(:data:`ARRAYS`, plus ``k_tip`` and ``mac``) and rebuilds it without the generator, as
:mod:`rompc_core.euler.geometry` does for the 2-D section.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompc_core.euler.geometry import check_shapes

#: the geometry's arrays, in the order of the dataclass fields
ARRAYS = (
    "nodes",
    "volume",
    "centre",
    "iface_area",
    "iface_centre",
    "iface_moment",
    "jface_area",
    "jface_centre",
    "jface_moment",
    "kface_area",
    "kface_centre",
    "kface_moment",
    "y_stations",
)


@dataclass(frozen=True)
class CellGeometry3D:
    """Arrays (m): ``nodes`` (3, ni, nj+1, nk+1); ``volume`` (ni, nj, nk); ``centre``
    (3, ni, nj, nk); the ``i``-faces (3, ni, nj, nk), ``j``-faces (3, ni, nj+1, nk) and
    ``k``-faces (3, ni, nj, nk+1): area vectors towards ``+d``, centres and moments;
    ``y_stations`` (nk+1).  ``k_tip``: the cell layers with a wall face (wing and tip
    cap; the slit beyond); ``mac``: the mean aerodynamic chord (the solver's length)."""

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
    y_stations: np.ndarray
    k_tip: int
    mac: float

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

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by name (:data:`ARRAYS`)."""
        return {name: getattr(self, name) for name in ARRAYS}


def geometry3d_from_arrays(
    arrays: dict[str, np.ndarray], k_tip: int, mac: float, where: str = "geometry"
) -> CellGeometry3D:
    """A :class:`CellGeometry3D` from stored arrays, with every shape checked (ValueError
    naming the array and the expected shape)."""
    missing = [name for name in ARRAYS if name not in arrays]
    if missing:
        raise ValueError(f"{where}: missing the mesh arrays {', '.join(missing)}")
    a = {name: np.asarray(arrays[name], dtype=float) for name in ARRAYS}
    if a["volume"].ndim != 3:
        raise ValueError(f"{where}: volume must be (ni, nj, nk), got {a['volume'].shape}")
    ni, nj, nk = a["volume"].shape
    cells, faces_j, faces_k = (3, ni, nj, nk), (3, ni, nj + 1, nk), (3, ni, nj, nk + 1)
    shapes = {
        "nodes": (3, ni, nj + 1, nk + 1), "volume": (ni, nj, nk), "centre": cells,
        "iface_area": cells, "iface_centre": cells, "iface_moment": cells,
        "jface_area": faces_j, "jface_centre": faces_j, "jface_moment": faces_j,
        "kface_area": faces_k, "kface_centre": faces_k, "kface_moment": faces_k,
        "y_stations": (nk + 1,),
    }  # fmt: skip
    check_shapes(a, shapes, where)
    if np.any(a["volume"] <= 0.0):
        raise ValueError(f"{where}: volume must be positive (a folded cell)")
    if isinstance(k_tip, bool) or not isinstance(k_tip, int | np.integer) or not 0 < k_tip <= nk:
        raise ValueError(f"{where}: k_tip must be an integer in 1..{nk}, got {k_tip!r}")
    if (
        isinstance(mac, bool)
        or not isinstance(mac, int | float)
        or not np.isfinite(mac)
        or mac <= 0
    ):
        raise ValueError(f"{where}: mac must be a positive number (m), got {mac!r}")
    return CellGeometry3D(**a, k_tip=int(k_tip), mac=float(mac))
