"""Saving and loading the linear aerodynamic model (eqs. 3-4) with its metadata.

The model is stored as a :mod:`rompc_core.bundle` (versioned ``.npz``, a SHA-256 per
array, atomic write) whose metadata carry the mesh level, flow state, trim, UAV
and scales, and ``kind = "linear-aero"``.
"""

from __future__ import annotations

import os

from offline.cfd.linearise import LinearAeroModel
from rompc_core.bundle import Bundle, BundleError, load_bundle, save_bundle

KIND = "linear-aero"
FIELDS = ("A0", "H0", "C0", "G0", "P0", "E0", "E1", "B0", "D0", "M", "w0")


class ModelFileError(BundleError):
    """A model file is missing, corrupt or of the wrong kind or version."""


def save_linear_model(model: LinearAeroModel, path: str | os.PathLike) -> None:
    arrays = {name: getattr(model, name) for name in FIELDS}
    save_bundle(Bundle(arrays=arrays, config={}, meta=dict(model.meta, kind=KIND)), path)


def load_linear_model(path: str | os.PathLike) -> LinearAeroModel:
    try:
        bundle = load_bundle(path, required=FIELDS)
    except BundleError as exc:
        raise ModelFileError(str(exc)) from exc
    if bundle.meta.get("kind") != KIND:
        raise ModelFileError(f"{path}: a {bundle.meta.get('kind')!r} bundle, expected {KIND!r}")
    meta = {k: v for k, v in bundle.meta.items() if k != "kind"}
    return LinearAeroModel(meta=meta, **{name: bundle[name] for name in FIELDS})
