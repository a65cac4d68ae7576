"""Model interface (a): a linearised aerodynamic model coupled to our rigid body.

The ROM and controller stages take an :class:`AeroVehicleModel`, not the CFD code's
build: the fluid operators of eqs. (3)-(4) (:class:`~offline.cfd.linearise.LinearAeroModel`:
``A0 dw' = -H0 dw - G0 xi - C0 xi_dot``, loads ``P0 dw`` and the rigid-body blocks
``M, E0, E1, B0, D0``), the trim that the graph's absolute commands add, a *fluid
order* for every fluid-sized sparse LU (:mod:`rompc_core.sparse_lu`), the key that
identifies the operators in the caches, and the provenance written into the bundle.
It comes from one of two places:

* :func:`model_from_cfd` our CFD build: the key is the CFD stage's cache key and the
  order the O-grid's nested dissection, so the default bundle is what it always was;
* :func:`model_from_wing3d` our 3-D wing's build: its stage's key, the nested dissection
  of its cell graph (the O-H mesh with its slit);
* :func:`load_aero_model` a file written by any CFD code, of any mesh: the order is
  the automatic nested dissection of the pattern of ``H0`` and the key the file's
  SHA-256.  Two layouts are read (``docs/model_import.md``, "Aerodynamic models"):
  the ``linear-aero`` bundle that ``python -m offline.cli cfd --model FILE`` writes,
  and a plain ``.npz`` with the arrays (``H0`` dense or as ``H0_data, H0_indices,
  H0_indptr, H0_shape``) and the trim scalars ``thrust0_N, moment0_Nm, theta0_rad,
  v0, gamma0_deg``.

Bad files raise :class:`AeroModelError` naming the field and what was expected.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from offline.artifacts import sha256_file
from offline.cfd.build import CFDBuild
from offline.cfd.linearise import LinearAeroModel
from offline.cfd.storage import FIELDS, ModelFileError, load_linear_model
from offline.cfd3d.build import Wing3DBuild
from rompc_core.sparse_lu import grid_permutation, nested_dissection

#: trim scalars of a plain ``.npz`` (SI; angles in rad except ``gamma0_deg``)
TRIM_SCALARS = ("thrust0_N", "moment0_Nm", "theta0_rad", "v0", "gamma0_deg")
_OPTIONAL = ("w0",)


class AeroModelError(ValueError):
    """An aerodynamic model file is unreadable or inconsistent; the message names the field."""


@dataclass(frozen=True)
class AeroVehicleModel:
    """The fluid operators, their fluid order, cache key and provenance (module docstring).

    ``provenance`` goes into the bundle's meta, ``config`` into its configuration (and
    so its hash): our CFD's configuration, or the file's name and SHA-256.
    """

    aero: LinearAeroModel
    fluid_order: np.ndarray
    key: str
    provenance: dict[str, Any]
    config: dict[str, Any]

    @property
    def n_fluid(self) -> int:
        return self.aero.n_cfd

    @property
    def mass(self) -> float:
        return float(self.aero.M[0, 0])

    @property
    def inertia_y(self) -> float:
        return float(self.aero.M[2, 2])


def model_from_cfd(build: CFDBuild) -> AeroVehicleModel:
    """Our CFD model: grid order, the CFD stage's key, its configuration as provenance."""
    mesh = build.mesh
    return AeroVehicleModel(
        aero=build.model,
        fluid_order=grid_permutation(mesh.ni, mesh.nj),
        key=str(build.model.meta.get("cache_key", "")),
        provenance={"source": "cfd", "grid": [mesh.ni, mesh.nj], "n_fluid": build.model.n_cfd},
        config={"cfd": build.config.as_dict()},
    )


def model_from_wing3d(build: Wing3DBuild) -> AeroVehicleModel:
    """Our 3-D wing: nested dissection of its cell graph, the stage's key and configuration."""
    mesh = build.mesh
    return AeroVehicleModel(
        aero=build.model,
        fluid_order=build.problem().fill_order(),
        key=str(build.model.meta.get("cache_key", "")),
        provenance={
            "source": "cfd3d",
            "grid": list(mesh.shape),
            "n_fluid": build.model.n_cfd,
        },
        config={"cfd3d": build.config.as_dict()},
    )


def _is_bundle(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as z:
            return "__header__.npy" in z.namelist()
    except zipfile.BadZipFile as exc:
        raise AeroModelError(f"{path}: not an .npz file ({exc})") from exc


def _read_plain(path: Path) -> LinearAeroModel:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile) as exc:
        raise AeroModelError(f"{path}: could not be read as .npz ({exc})") from exc
    fields: dict[str, Any] = {}
    for name in FIELDS:
        parts = [f"{name}_{p}" for p in ("data", "indices", "indptr", "shape")]
        if name in arrays:
            fields[name] = arrays[name]
        elif all(p in arrays for p in parts):
            d, i, p, s = (arrays[k] for k in parts)
            try:
                fields[name] = sp.csr_matrix((d, i, p), shape=tuple(int(v) for v in s.ravel()))
            except ValueError as exc:
                raise AeroModelError(f"{path}: CSR parts of {name} are invalid ({exc})") from exc
        elif name not in _OPTIONAL:
            raise AeroModelError(
                f"{path}: missing {name} (expected the arrays {', '.join(FIELDS)}; "
                f"a sparse one may be stored as {', '.join(parts)})"
            )
    meta: dict[str, Any] = {}
    for name in TRIM_SCALARS:
        if name not in arrays:
            raise AeroModelError(f"{path}: missing the trim scalar {name}")
        value = np.asarray(arrays[name])
        if value.size != 1 or not np.issubdtype(value.dtype, np.number):
            raise AeroModelError(f"{path}: {name} must be one number, got shape {value.shape}")
        meta[name] = float(value.ravel()[0])
    meta["flight"] = {"v0": meta.pop("v0"), "gamma0_deg": meta.pop("gamma0_deg")}
    a0 = np.asarray(fields["A0"])
    fields.setdefault("w0", np.zeros(a0.size if a0.ndim == 1 else a0.shape[0]))
    return LinearAeroModel(meta=meta, **fields)


def _dense(name: str, value: Any, shape: tuple[int, int], path: Path) -> np.ndarray:
    arr = value.toarray() if sp.issparse(value) else np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise AeroModelError(f"{path}: {name} must be {shape[0]} x {shape[1]}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AeroModelError(f"{path}: {name} has non-finite entries")
    return arr


def check_aero_model(model: LinearAeroModel, path: Path) -> LinearAeroModel:
    """Shapes, finiteness, ``A0 > 0`` (diagonal), ``M`` symmetric positive definite and
    the trim fields; returns the model with dense blocks and a CSR ``H0``."""
    a0 = model.A0.diagonal() if sp.issparse(model.A0) else np.asarray(model.A0, dtype=float)
    if sp.issparse(model.A0) and (model.A0 - sp.diags(a0)).count_nonzero():
        raise AeroModelError(f"{path}: A0 must be diagonal (a finite-volume cell-area matrix)")
    if a0.ndim == 2:
        raise AeroModelError(f"{path}: A0 must be the diagonal (a vector of n), got {a0.shape}")
    n = a0.size
    if n == 0 or not np.all(np.isfinite(a0)) or np.any(a0 <= 0.0):
        raise AeroModelError(f"{path}: A0 must be {n or 'n'} positive finite numbers")
    h0 = sp.csr_matrix(model.H0, dtype=float)
    if h0.shape != (n, n):
        raise AeroModelError(f"{path}: H0 must be {n} x {n} (A0 has {n}), got {h0.shape}")
    if not np.all(np.isfinite(h0.data)):
        raise AeroModelError(f"{path}: H0 has non-finite entries")
    blocks = {
        "C0": (n, 3), "G0": (n, 3), "P0": (3, n), "E0": (3, 3), "E1": (3, 3),
        "B0": (3, 2), "D0": (3, 3), "M": (3, 3),
    }  # fmt: skip
    dense = {k: _dense(k, getattr(model, k), s, path) for k, s in blocks.items()}
    m = dense["M"]
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-12 * np.abs(m).max()):
        raise AeroModelError(f"{path}: M must be symmetric")
    if np.any(np.linalg.eigvalsh(m) <= 0.0):
        raise AeroModelError(f"{path}: M must be positive definite (mass, mass, inertia)")
    w0 = np.asarray(model.w0, dtype=float).ravel()
    if w0.size != n or not np.all(np.isfinite(w0)):
        raise AeroModelError(f"{path}: w0 must be {n} finite numbers, got {w0.size}")
    meta = dict(model.meta)
    flight = meta.get("flight")
    for name in ("thrust0_N", "moment0_Nm", "theta0_rad"):
        if not isinstance(meta.get(name), (int, float)) or not np.isfinite(meta[name]):
            raise AeroModelError(f"{path}: the trim field {name} must be a finite number")
    if not isinstance(flight, dict):
        raise AeroModelError(f"{path}: the trim field flight must hold v0 and gamma0_deg")
    for name in ("v0", "gamma0_deg"):
        if not isinstance(flight.get(name), (int, float)) or not np.isfinite(flight[name]):
            raise AeroModelError(f"{path}: the trim field flight.{name} must be a finite number")
    if flight["v0"] <= 0.0:
        raise AeroModelError(f"{path}: flight.v0 must be a positive speed (m/s)")
    return LinearAeroModel(A0=a0, H0=h0, w0=w0, meta=meta, **dense)


def load_aero_model(path: str | Path) -> AeroVehicleModel:
    """An aerodynamic model from a file (module docstring), checked, with its fluid order."""
    path = Path(path)
    if not path.is_file():
        raise AeroModelError(f"model: file not found: {path}")
    if _is_bundle(path):
        try:
            raw = load_linear_model(path)
        except ModelFileError as exc:
            raise AeroModelError(f"model: {exc}") from exc
    else:
        raw = _read_plain(path)
    model = check_aero_model(raw, path)
    digest = sha256_file(path)
    order = nested_dissection(abs(model.H0) + sp.diags(model.A0))
    return AeroVehicleModel(
        aero=model,
        fluid_order=order,
        key=digest[:16],
        provenance={"source": "file", "file": path.name, "sha256": digest, "n_fluid": model.n_cfd},
        config={"model": {"file": path.name, "sha256": digest}},
    )


__all__ = [
    "TRIM_SCALARS",
    "AeroModelError",
    "AeroVehicleModel",
    "check_aero_model",
    "load_aero_model",
    "model_from_cfd",
]
