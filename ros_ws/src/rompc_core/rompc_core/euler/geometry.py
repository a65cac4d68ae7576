"""Finite-volume geometry of a structured O-grid in the body's reference position.

What the residual (:mod:`rompc_core.euler.residual`) reads of a mesh: cell areas and
face normals, lengths and mid-points, all in chord units.  The mesh generator
(:mod:`offline.cfd.mesh`) builds it; the nonlinear plant's artifact stores its arrays
(:data:`ARRAYS`) and rebuilds it without the generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the geometry's arrays, in the order of the dataclass fields
ARRAYS = (
    "nodes",
    "area",
    "centroid",
    "jface_normal",
    "jface_length",
    "jface_mid",
    "iface_normal",
    "iface_length",
    "iface_mid",
    "wall_distance",
)


@dataclass(frozen=True)
class CellGeometry:
    """Arrays (chord units): ``nodes`` (ni, nj+1, 2); ``area`` (ni, nj); ``centroid``
    (2, ni, nj); for the j-faces (constant j, between cells (i, j-1) and (i, j), j = 0 the
    wall, j = nj the far field) ``jface_normal`` (2, ni, nj+1) unit normals pointing to
    +j, ``jface_length`` (ni, nj+1) and ``jface_mid`` (2, ni, nj+1); for the i-faces
    (between cells (i-1, j) and (i, j)) ``iface_normal`` (2, ni, nj), ``iface_length``
    (ni, nj), ``iface_mid`` (2, ni, nj); ``wall_distance`` (ni, 2): distance of the
    centroids of cells j = 0, 1 from the wall."""

    nodes: np.ndarray
    area: np.ndarray
    centroid: np.ndarray
    jface_normal: np.ndarray
    jface_length: np.ndarray
    jface_mid: np.ndarray
    iface_normal: np.ndarray
    iface_length: np.ndarray
    iface_mid: np.ndarray
    wall_distance: np.ndarray

    @property
    def ni(self) -> int:
        return int(self.area.shape[0])

    @property
    def nj(self) -> int:
        return int(self.area.shape[1])

    @property
    def n_cells(self) -> int:
        return self.ni * self.nj

    @property
    def n_cfd(self) -> int:
        return 4 * self.n_cells

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by name (:data:`ARRAYS`)."""
        return {name: getattr(self, name) for name in ARRAYS}


def check_shapes(arrays: dict[str, np.ndarray], shapes: dict, where: str) -> None:
    """ValueError naming the first array of ``shapes`` with another shape or a
    non-finite entry (the 2-D and the 3-D geometry's loaders)."""
    for name, shape in shapes.items():
        if arrays[name].shape != shape:
            raise ValueError(f"{where}: {name} must have shape {shape}, got {arrays[name].shape}")
        if not np.all(np.isfinite(arrays[name])):
            raise ValueError(f"{where}: {name} has non-finite entries")


def geometry_from_arrays(arrays: dict[str, np.ndarray], where: str = "geometry") -> CellGeometry:
    """A :class:`CellGeometry` from stored arrays, with the shapes checked (ValueError
    naming the array and the expected shape)."""
    missing = [name for name in ARRAYS if name not in arrays]
    if missing:
        raise ValueError(f"{where}: missing the mesh arrays {', '.join(missing)}")
    a = {name: np.asarray(arrays[name], dtype=float) for name in ARRAYS}
    if a["area"].ndim != 2:
        raise ValueError(f"{where}: area must be (ni, nj), got {a['area'].shape}")
    ni, nj = a["area"].shape
    shapes = {
        "nodes": (ni, nj + 1, 2), "area": (ni, nj), "centroid": (2, ni, nj),
        "jface_normal": (2, ni, nj + 1), "jface_length": (ni, nj + 1),
        "jface_mid": (2, ni, nj + 1), "iface_normal": (2, ni, nj),
        "iface_length": (ni, nj), "iface_mid": (2, ni, nj), "wall_distance": (ni, 2),
    }  # fmt: skip
    check_shapes(a, shapes, where)
    if np.any(a["area"] <= 0.0):
        raise ValueError(f"{where}: area must be positive (a folded cell)")
    return CellGeometry(**a)
