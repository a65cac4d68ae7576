"""The nonlinear aircraft's file: what the nonlinear plant needs besides the bundle.

Schema ``nonlinear-aircraft/1`` on :mod:`rompc_core.bundle` (versioned ``.npz``, a
SHA-256 per array, atomic write): the mesh geometry
(:data:`rompc_core.euler.geometry.ARRAYS`), the trim flow ``w0`` (interleaved, solver
units), and in its meta the :class:`~rompc_core.nonlinear_aircraft.AircraftConstants`,
the flux options and ``fom_digest``, the digest of the linear FOM whose ``A`` is the
aircraft's Jacobian at trim (:func:`rompc_core.nonlinear_plant.fom_digest`): the plant
refuses a controller bundle of another model.  ``python -m offline.cli run`` writes it
next to the controller bundle for our CFD models (``out/nonlinear_aircraft.npz``); an
imported linear model has none (there is no nonlinear residual to fly).
"""

from __future__ import annotations

import os
from dataclasses import asdict, fields

import numpy as np

from rompc_core.bundle import BundleError, load_schema_bundle, save_schema_bundle
from rompc_core.euler.flux import FluxOptions
from rompc_core.euler.geometry import ARRAYS, CellGeometry, geometry_from_arrays
from rompc_core.nonlinear_aircraft import AircraftConstants, NonlinearAircraft
from rompc_core.nonlinear_plant import NonlinearPlant, fom_digest
from rompc_core.sparse_lu import grid_permutation
from rompc_core.systems import DescriptorSystem

SCHEMA = "nonlinear-aircraft/1"
FILE_NAME = "nonlinear_aircraft.npz"
FIELDS = (*ARRAYS, "w0")
META = ("constants", "flux", "fom_digest")


def save_nonlinear_aircraft(
    path: str | os.PathLike,
    geometry: CellGeometry,
    w0: np.ndarray,
    constants: AircraftConstants,
    flux: FluxOptions,
    fom: DescriptorSystem,
    config: dict,
) -> None:
    """Write the file (atomically); ``fom``: the linear FOM at the same trim."""
    arrays = dict(geometry.arrays(), w0=np.asarray(w0, dtype=float).ravel())
    meta = {"constants": constants.as_dict(), "flux": asdict(flux), "fom_digest": fom_digest(fom)}
    save_schema_bundle(
        path, arrays, meta, config, fields=FIELDS, meta_keys=META, schema=SCHEMA,
        what="nonlinear aircraft",
    )  # fmt: skip


def load_nonlinear_aircraft(path: str | os.PathLike) -> tuple[NonlinearAircraft, str]:
    """``(aircraft, fom_digest)`` from the file; :class:`BundleError` names what is wrong."""
    b = load_schema_bundle(
        path, fields=FIELDS, meta_keys=META, schema=SCHEMA,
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
        geometry = geometry_from_arrays(b.arrays, where=str(path))
        aircraft = NonlinearAircraft(
            geometry, AircraftConstants(**const), b.arrays["w0"], FluxOptions(**flux)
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
    g = aircraft.problem.mesh
    return NonlinearPlant(aircraft, fom, dt=dt, order=grid_permutation(g.ni, g.nj), **settings)


def nonlinear_plant(
    path: str | os.PathLike, fom: DescriptorSystem, dt: float, **settings
) -> NonlinearPlant:
    """:func:`plant_for` the aircraft of the file at ``path``."""
    aircraft, digest = load_nonlinear_aircraft(path)
    try:
        return plant_for(aircraft, digest, fom, dt, **settings)
    except BundleError as exc:
        raise BundleError(f"{path}: {exc}") from None
