"""The bundle: one versioned artifact with everything the nodes need.

A bundle is a single ``.npz`` file of named arrays (sparse matrices stored as their
CSR parts ``<name>__data/__indices/__indptr/__shape``) plus a JSON header with the
format name and version, the configuration it was built from, its hash, and a
SHA-256 per array.  It is written atomically (:mod:`offline.artifacts`) and loaded
with validation: wrong format or version, a missing field, a hash mismatch or a
configuration other than the expected one raise :class:`BundleError` naming what
is wrong.  Which fields must be present is the caller's schema (``required``).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from rompc_core.files import atomic_path, jsonable

FORMAT = "uav-rompc/bundle"
VERSION = 1
_SPARSE_PARTS = ("data", "indices", "indptr", "shape")


class BundleError(ValueError):
    """A bundle is missing, corrupt, of another version or of another configuration."""


@dataclass
class Bundle:
    arrays: dict[str, np.ndarray | sp.csr_matrix]
    config: dict[str, Any]
    meta: dict[str, Any] = field(default_factory=dict)
    #: SHA-256 of the header's configuration hash, meta and per-array digests (what the
    #: file holds, not only what it was built from); "" for a bundle not loaded from a file
    content_hash: str = ""

    @property
    def config_hash(self) -> str:
        return _config_hash(self.config)

    def __getitem__(self, name: str):
        try:
            return self.arrays[name]
        except KeyError:
            raise BundleError(f"bundle has no field {name!r}") from None


def _config_hash(config: dict) -> str:
    text = json.dumps(jsonable(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _content_hash(header: dict) -> str:
    """Digest of what a bundle file holds: config hash, meta and every array's SHA-256."""
    keys = ("config_hash", "meta", "sha256")
    text = json.dumps({k: header.get(k) for k in keys}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(str(a.dtype).encode() + str(a.shape).encode())
    h.update(a.tobytes())
    return h.hexdigest()


def save_bundle(bundle: Bundle, path: str | os.PathLike) -> None:
    flat: dict[str, np.ndarray] = {}
    kinds: dict[str, str] = {}
    for name, value in bundle.arrays.items():
        if "__" in name:
            raise BundleError(f"bundle field names may not contain '__': {name!r}")
        if sp.issparse(value):
            csr = sp.csr_matrix(value)
            parts = (csr.data, csr.indices, csr.indptr, np.array(csr.shape))
            for part, arr in zip(_SPARSE_PARTS, parts, strict=True):
                flat[f"{name}__{part}"] = arr
            kinds[name] = "csr"
        else:
            arr = np.asarray(value)
            if arr.dtype == object:
                raise BundleError(f"bundle field {name!r} is not a numeric array")
            flat[name] = arr
            kinds[name] = "dense"
    header = {
        "format": FORMAT,
        "version": VERSION,
        "config": jsonable(bundle.config),
        "config_hash": _config_hash(bundle.config),
        "meta": jsonable(bundle.meta),
        "kinds": kinds,
        "sha256": {key: _digest(arr) for key, arr in flat.items()},
    }
    with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as f:
        np.savez(f, __header__=np.array(json.dumps(header)), **flat)


_HEADER = {"sha256": dict, "kinds": dict, "config": dict, "meta": dict, "config_hash": str}


def _check_header(path: Path, header: dict) -> None:
    """Every field of the header is there with its type (a clear error, not a KeyError)."""
    for key, kind in _HEADER.items():
        if not isinstance(header.get(key), kind):
            raise BundleError(
                f"{path}: the bundle header has no {key!r} {kind.__name__} "
                f"(got {type(header.get(key)).__name__}); the file is damaged or not ours"
            )
    unknown = sorted(set(header["kinds"].values()) - {"csr", "dense"})
    if unknown:
        raise BundleError(f"{path}: unknown field kind(s) {unknown} in the header")


def bundle_schema(path: str | os.PathLike) -> str | None:
    """The ``schema`` of a bundle file's meta, read from its header alone (no array is
    loaded); None if the file has no readable header (:func:`load_bundle` then says why)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["__header__"]))
        schema = header["meta"]["schema"]
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return None
    return schema if isinstance(schema, str) else None


def load_bundle(
    path: str | os.PathLike, required: tuple[str, ...] = (), expected_config_hash: str | None = None
) -> Bundle:
    """Load and validate a bundle; ``required`` fields must all be there."""
    path = Path(path)
    if not path.is_file():
        raise BundleError(f"bundle not found: {path} (build it with the offline pipeline)")
    try:
        with np.load(path, allow_pickle=False) as z:
            flat = {k: z[k] for k in z.files}
    except Exception as exc:
        raise BundleError(f"{path}: not a readable bundle ({exc})") from exc
    if "__header__" not in flat:
        raise BundleError(f"{path}: missing the bundle header")
    try:
        header = json.loads(str(flat.pop("__header__")))
    except json.JSONDecodeError as exc:
        raise BundleError(f"{path}: the bundle header is not JSON ({exc})") from None
    if not isinstance(header, dict):
        raise BundleError(f"{path}: the bundle header is not a JSON object")
    if header.get("format") != FORMAT:
        raise BundleError(f"{path}: format {header.get('format')!r}, expected {FORMAT!r}")
    if header.get("version") != VERSION:
        raise BundleError(
            f"{path}: bundle version {header.get('version')}, this code reads version {VERSION}"
            " (rebuild the bundle)"
        )
    _check_header(path, header)
    for key, digest in header["sha256"].items():
        if key not in flat:
            raise BundleError(f"{path}: field {key!r} listed in the header is missing")
        if _digest(flat[key]) != digest:
            raise BundleError(f"{path}: content hash mismatch in field {key!r}")
    if expected_config_hash is not None and header["config_hash"] != expected_config_hash:
        raise BundleError(
            f"{path}: built from another configuration (hash {header['config_hash'][:12]}, "
            f"expected {expected_config_hash[:12]}); rebuild the bundle for this configuration"
        )
    arrays: dict[str, np.ndarray | sp.csr_matrix] = {}
    for name, kind in header["kinds"].items():
        try:
            if kind == "csr":
                data, indices, indptr, shape = (flat[f"{name}__{p}"] for p in _SPARSE_PARTS)
                arrays[name] = sp.csr_matrix((data, indices, indptr), shape=tuple(shape))
            else:
                arrays[name] = flat[name]
        except (KeyError, ValueError, TypeError) as exc:
            raise BundleError(f"{path}: field {name!r} is damaged ({exc})") from None
    missing = [name for name in required if name not in arrays]
    if missing:
        raise BundleError(f"{path}: missing field(s) {', '.join(missing)}")
    return Bundle(
        arrays=arrays,
        config=header["config"],
        meta=header["meta"],
        content_hash=_content_hash(header),
    )


@dataclass
class SchemaBundle:
    """A loaded bundle of one schema: its fields as attributes (``b.K``), its meta,
    configuration and hashes (:func:`load_schema_bundle`; the kinds subclass it)."""

    arrays: dict[str, Any]
    meta: dict[str, Any]
    config: dict[str, Any]
    config_hash: str
    content_hash: str = ""  # Bundle.content_hash of the file it came from

    @property
    def bundle_id(self) -> str:
        """Short content digest (12 hex digits of :attr:`content_hash`): the bundle's identity
        on the graph's messages (msgs_util.convert, "bundle tag"); "" when not from a file."""
        return self.content_hash[:12]

    @property
    def dt(self) -> float:
        """The MPC step (s)."""
        return float(self.meta["dt"])

    @property
    def substeps(self) -> int:
        """Substeps of the loop per MPC step."""
        return int(self.meta["substeps"])

    @property
    def h(self) -> float:
        """The substep of the loop (s)."""
        return self.dt / self.substeps

    @property
    def horizon(self) -> int:
        return int(self.meta["horizon"])

    def __getattr__(self, name: str):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @classmethod
    def from_bundle(cls, b: Bundle):
        return cls(
            arrays=dict(b.arrays),
            meta=dict(b.meta),
            config=b.config,
            config_hash=b.config_hash,
            content_hash=b.content_hash,
        )


def save_schema_bundle(
    path: str | os.PathLike,
    arrays: dict[str, Any],
    meta: dict[str, Any],
    config: dict,
    *,
    fields: tuple[str, ...],
    meta_keys: tuple[str, ...],
    schema: str,
    what: str,
) -> None:
    """Save a bundle of one schema: every field and meta key present, every array finite
    (``what`` names the kind in the errors, e.g. ``"controller bundle"``)."""
    missing = [f for f in fields if f not in arrays]
    if missing:
        raise ValueError(f"{what}: missing field(s) {', '.join(missing)}")
    missing_meta = [k for k in meta_keys if k not in meta]
    if missing_meta:
        raise ValueError(f"{what}: missing meta {', '.join(missing_meta)}")
    for name, value in arrays.items():
        data = value.data if sp.issparse(value) else np.asarray(value)
        if not np.all(np.isfinite(data)):
            raise ValueError(f"{what}: field {name} has non-finite entries")
    save_bundle(Bundle(arrays=dict(arrays), config=config, meta={**meta, "schema": schema}), path)


def load_schema_bundle(
    path: str | os.PathLike,
    *,
    fields: tuple[str, ...],
    meta_keys: tuple[str, ...],
    schema: str,
    expected_config_hash: str | None = None,
    missing_hint: str = "build it with ./run.sh",
) -> Bundle:
    """Load a bundle of one schema and check it: the schema, every field and meta key,
    finite numbers and (when given) the configuration hash; :class:`BundleError` names
    what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise BundleError(f"bundle not found: {path} ({missing_hint})")
    b = load_bundle(path, required=fields)
    if b.meta.get("schema") != schema:
        raise BundleError(
            f"{path}: schema {b.meta.get('schema')!r}, expected {schema!r} (rebuild the bundle)"
        )
    missing = [k for k in meta_keys if k not in b.meta]
    if missing:
        raise BundleError(f"{path}: missing meta field(s) {', '.join(missing)}")
    for name, value in b.arrays.items():  # a bundle written by other code than ours
        data = value.data if sp.issparse(value) else np.asarray(value)
        if not np.issubdtype(data.dtype, np.number) or not np.all(np.isfinite(data)):
            raise BundleError(f"{path}: field {name} is not finite numbers")
    if expected_config_hash is not None and b.config_hash != expected_config_hash:
        raise BundleError(
            f"{path} was built from another configuration (hash {b.config_hash[:12]}, "
            f"expected {expected_config_hash[:12]})"
        )
    return b
