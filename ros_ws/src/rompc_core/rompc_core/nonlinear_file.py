"""The nonlinear aircraft's file: what the nonlinear plant needs besides the bundle.

Two schemas on :mod:`rompc_core.bundle` (versioned ``.npz``, a SHA-256 per array, atomic
write), one per CFD model: ``nonlinear-aircraft/2`` for the 2-D section (the mesh
arrays of :data:`rompc_core.euler.geometry.ARRAYS`) and ``nonlinear-aircraft-3d/1``
for the 3-D wing (:data:`rompc_core.euler.geometry3d.ARRAYS`, with ``k_tip`` and
``mac`` in its meta ``geometry``).  Both hold the trim flow ``w0`` (interleaved,
solver units), and in their meta the
:class:`~rompc_core.nonlinear_aircraft.AircraftConstants`, the flux options and
``fom_digest``, the digest of the linear FOM whose ``A`` is the aircraft's Jacobian at
trim (:func:`rompc_core.nonlinear_plant.fom_digest`): the plant refuses a controller
bundle of another model.  ``python -m offline.cli run`` writes it next to the controller
bundle for our CFD models (``out/nonlinear_aircraft.npz``); an imported linear model
has none (there is no nonlinear residual to fly).
"""

from __future__ import annotations

import os
from dataclasses import asdict, fields

import numpy as np

from rompc_core.bundle import (
    BundleError,
    bundle_schema,
    load_schema_bundle,
    save_schema_bundle,
)
from rompc_core.euler import geometry, geometry3d
from rompc_core.euler.flux import FluxOptions
from rompc_core.euler.geometry import CellGeometry, geometry_from_arrays
from rompc_core.euler.geometry3d import CellGeometry3D, geometry3d_from_arrays
from rompc_core.nonlinear_aircraft import AircraftConstants, NonlinearAircraft
from rompc_core.nonlinear_plant import NonlinearPlant, fom_digest
from rompc_core.systems import DescriptorSystem

SCHEMA = "nonlinear-aircraft/2"
SCHEMA_3D = "nonlinear-aircraft-3d/1"
FILE_NAME = "nonlinear_aircraft.npz"
FIELDS = (*geometry.ARRAYS, "w0")
FIELDS_3D = (*geometry3d.ARRAYS, "w0")
META = ("constants", "flux", "fom_digest")
META_3D = (*META, "geometry")
#: each schema's fields and meta keys
LAYOUTS = {SCHEMA: (FIELDS, META), SCHEMA_3D: (FIELDS_3D, META_3D)}


def save_nonlinear_aircraft(
    path: str | os.PathLike,
    mesh: CellGeometry | CellGeometry3D,
    w0: np.ndarray,
    constants: AircraftConstants,
    flux: FluxOptions,
    fom: DescriptorSystem,
    config: dict,
) -> None:
    """Write the file (atomically); ``fom``: the linear FOM at the same trim."""
    arrays = dict(mesh.arrays(), w0=np.asarray(w0, dtype=float).ravel())
    meta = {"constants": constants.as_dict(), "flux": asdict(flux), "fom_digest": fom_digest(fom)}
    schema = SCHEMA_3D if isinstance(mesh, CellGeometry3D) else SCHEMA
    if schema == SCHEMA_3D:
        meta["geometry"] = {"k_tip": int(mesh.k_tip), "mac": float(mesh.mac)}
    fields, meta_keys = LAYOUTS[schema]
    save_schema_bundle(
        path, arrays, meta, config, fields=fields, meta_keys=meta_keys, schema=schema,
        what="nonlinear aircraft",
    )  # fmt: skip


def load_nonlinear_aircraft(path: str | os.PathLike) -> tuple[NonlinearAircraft, str]:
    """``(aircraft, fom_digest)`` from the file; :class:`BundleError` names what is wrong."""
    # the 3-D schema by its header; anything else (a missing file too) is checked as 2-D
    schema = SCHEMA_3D if bundle_schema(path) == SCHEMA_3D else SCHEMA
    fields_, meta_keys = LAYOUTS[schema]
    b = load_schema_bundle(
        path, fields=fields_, meta_keys=meta_keys, schema=schema,
        missing_hint="python -m offline.cli run writes it next to the controller bundle",
    )  # fmt: skip
    const = b.meta["constants"]
    names = {f.name for f in fields(AircraftConstants)}
    if not isinstance(const, dict) or set(const) != names:
        raise BundleError(f"{path}: meta constants must hold exactly {', '.join(sorted(names))}")
    flux = b.meta["flux"]
    flux_names = {f.name for f in fields(FluxOptions)}
    if not isinstance(flux, dict) or set(flux) != flux_names:
        raise BundleError(f"{path}: meta flux must hold exactly {', '.join(sorted(flux_names))}")
    try:
        if schema == SCHEMA_3D:
            info = b.meta["geometry"]
            if not isinstance(info, dict) or set(info) != {"k_tip", "mac"}:
                raise ValueError("meta geometry must hold exactly k_tip, mac")
            mesh = geometry3d_from_arrays(b.arrays, info["k_tip"], info["mac"], where=str(path))
        else:
            mesh = geometry_from_arrays(b.arrays, where=str(path))
        aircraft = NonlinearAircraft(
            mesh, AircraftConstants(**const), b.arrays["w0"], FluxOptions(**flux)
        )
    except (TypeError, ValueError) as exc:
        raise BundleError(f"{path}: {exc}") from None
    digest = b.meta["fom_digest"]
    if not isinstance(digest, str):
        raise BundleError(f"{path}: meta fom_digest must be a string")
    return aircraft, digest


def plant_for(
    aircraft: NonlinearAircraft, digest: str, fom: DescriptorSystem, dt: float, **settings
) -> NonlinearPlant:
    """The nonlinear plant of ``aircraft`` (loaded with its ``digest``) with the Jacobian
    ``fom`` (the controller bundle's FOM), after checking that the two are one model."""
    if fom_digest(fom) != digest:
        raise BundleError(
            f"the nonlinear aircraft was made for another linear FOM (digest {digest}, the "
            f"bundle's is {fom_digest(fom)}); rebuild both with python -m offline.cli run"
        )
    return NonlinearPlant(aircraft, fom, dt=dt, order=aircraft.fluid_order(), **settings)


def nonlinear_plant(
    path: str | os.PathLike, fom: DescriptorSystem, dt: float, **settings
) -> NonlinearPlant:
    """:func:`plant_for` the aircraft of the file at ``path``."""
    aircraft, digest = load_nonlinear_aircraft(path)
    try:
        return plant_for(aircraft, digest, fom, dt, **settings)
    except BundleError as exc:
        raise BundleError(f"{path}: {exc}") from None
