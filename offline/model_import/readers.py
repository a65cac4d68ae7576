"""Reading a user's descriptor system from MATLAB, MatrixMarket or ``.npz`` files.

The formats, the sign convention and the input/disturbance split are described in
:mod:`offline.model_import` (and ``docs/model_import.md``); a file whose ``E`` has zero
rows goes through :func:`offline.model_import.algebraic.split_algebraic`.
"""

from __future__ import annotations

import logging
import os
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
import scipy.sparse as sp
from scipy.io.matlab import MatReadError

from offline.model_import.algebraic import (
    MAX_ALGEBRAIC,
    algebraic_structure,
    split_algebraic,
)
from offline.model_import.errors import ModelImportError
from rompc_core.files import atomic_path
from rompc_core.systems import DescriptorSystem, SystemShapeError

log = logging.getLogger("offline.model_import")

_MATRICES = ("E", "A", "B", "C", "Bw", "D", "Dw")
_NAME_KEYS = ("input_names", "output_names", "disturbance_names")
_FORMATS = {"mat": "mat", "mtx": "mtx", "matrixmarket": "mtx", "npz": "npz"}
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _lower_map(keys, source: str) -> dict[str, str]:
    """Map lower-cased names to the names present; refuse names equal up to case."""
    out: dict[str, str] = {}
    for key in keys:
        low = key.lower()
        if low in out:
            raise ModelImportError(
                f"{source}: both {out[low]!r} and {key!r} are present; names are matched "
                "case-insensitively, keep only one"
            )
        out[low] = key
    return out


def _check_mat_version(path: Path) -> None:
    with open(path, "rb") as f:
        head = f.read(520)
    if (
        head.startswith(b"MATLAB 7.3")
        or head[:8] == _HDF5_SIGNATURE
        or head[512:520] == _HDF5_SIGNATURE
    ):
        raise ModelImportError(
            f"{path} is a MATLAB v7.3 (HDF5) MAT-file, which scipy.io.loadmat cannot read; "
            "re-save it in MATLAB with save('file.mat', ..., '-v7') or export the "
            "matrices to .npz or MatrixMarket (.mtx)"
        )


def _struct_fields(value: Any, what: str, source: str) -> dict[str, Any]:
    """Fields of a 1 x 1 MATLAB struct as loaded by ``loadmat`` (struct_as_record)."""
    arr = np.asarray(value)
    if arr.dtype.names is None or arr.size != 1:
        raise ModelImportError(f"{source}: {what} must be a 1 x 1 struct, got {arr.dtype}")
    record = arr.reshape(-1)[0]
    return {name: record[name] for name in arr.dtype.names}


def _pick(fields: dict[str, Any], source: str) -> dict[str, Any]:
    lower = _lower_map(fields, source)
    return {name: fields[lower[name.lower()]] for name in _MATRICES if name.lower() in lower}


def _read_mat(path: Path) -> tuple[dict[str, Any], str]:
    _check_mat_version(path)
    try:
        data = scipy.io.loadmat(path, squeeze_me=False, struct_as_record=True)
    except NotImplementedError as exc:  # scipy's own v7.3 message
        raise ModelImportError(
            f"{path}: {exc}; re-save with '-v7' or export to .npz/MatrixMarket"
        ) from exc
    except (MatReadError, ValueError, OSError, zlib.error) as exc:  # zlib: a broken v7 stream
        raise ModelImportError(f"{path} could not be read as a MAT-file (v4/v6/v7): {exc}") from exc
    variables = {k: v for k, v in data.items() if not k.startswith("__")}
    lower = _lower_map(variables, str(path))
    if "a" in lower:
        return _pick(variables, str(path)), f"{path} (top-level variables)"
    if "problem" in lower:
        source = f"{path} (Problem struct)"
        problem = _struct_fields(variables[lower["problem"]], "Problem", str(path))
        plower = _lower_map(problem, source)
        if "a" not in plower:
            raise ModelImportError(f"{source}: Problem has no field A")
        if "aux" not in plower:
            raise ModelImportError(
                f"{source}: Problem has no aux struct with E, B, C; this looks like a plain "
                "sparse matrix, not a model-reduction benchmark (expected Problem.A, "
                "Problem.aux.E, Problem.aux.B, Problem.aux.C)"
            )
        aux = _struct_fields(problem[plower["aux"]], "Problem.aux", source)
        raw = _pick(aux, source)
        raw.pop("A", None)
        raw["A"] = problem[plower["a"]]
        return raw, source
    raise ModelImportError(
        f"{path}: found neither a variable A (top-level E, A, B, C) nor a struct Problem "
        f"(SuiteSparse layout Problem.A, Problem.aux.E/B/C); variables present: "
        f"{sorted(variables) or 'none'}"
    )


def _mtx_files(path: Path) -> tuple[dict[str, Path], str]:
    """Paths of the MatrixMarket files that exist, by matrix name."""
    if path.is_dir():
        folder = path
        listing = _lower_map([p.name for p in folder.iterdir() if p.is_file()], str(folder))
        if "a.mtx" in listing:
            names = {k: f"{k}.mtx" for k in _MATRICES}
            layout = f"{folder}/ (A.mtx, E.mtx, ...)"
        elif f"{folder.name}.mtx".lower() in listing:
            names = {k: f"{folder.name}_{k}.mtx" for k in _MATRICES}
            names["A"] = f"{folder.name}.mtx"
            layout = f"{folder}/ (SuiteSparse {folder.name}.mtx, {folder.name}_E.mtx, ...)"
        else:
            raise ModelImportError(
                f"{folder}: expected A.mtx (with E.mtx, B.mtx, C.mtx) or the SuiteSparse "
                f"layout {folder.name}.mtx (with {folder.name}_B.mtx, ...) in this directory"
            )
    else:
        folder = path.parent
        listing = _lower_map([p.name for p in folder.iterdir() if p.is_file()], str(folder))
        fname = path.name
        if fname.lower().endswith("a.mtx"):
            prefix = fname[: -len("a.mtx")]
            names = {k: f"{prefix}{k}.mtx" for k in _MATRICES}
            layout = f"{path} (siblings {prefix}E.mtx, {prefix}B.mtx, ...)"
        else:
            stem = fname[: -len(".mtx")] if fname.lower().endswith(".mtx") else fname
            names = {k: f"{stem}_{k}.mtx" for k in _MATRICES}
            layout = f"{path} (SuiteSparse siblings {stem}_E.mtx, {stem}_B.mtx, ...)"
        names["A"] = fname
    found = {k: folder / listing[v.lower()] for k, v in names.items() if v.lower() in listing}
    return found, layout


def _read_mtx(path: Path) -> tuple[dict[str, Any], str]:
    files, layout = _mtx_files(path)
    raw: dict[str, Any] = {}
    for name, file in files.items():
        try:
            raw[name] = scipy.io.mmread(file)
        except (ValueError, OSError) as exc:
            raise ModelImportError(f"{file} could not be read as MatrixMarket: {exc}") from exc
    return raw, layout


def _read_npz(path: Path) -> tuple[dict[str, Any], str]:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (ValueError, OSError) as exc:
        raise ModelImportError(f"{path} could not be read as .npz: {exc}") from exc
    source = str(path)
    lower = _lower_map(arrays, source)
    raw: dict[str, Any] = {}
    for name in _MATRICES:
        key = name.lower()
        parts = {p: lower.get(f"{key}_{p}") for p in ("data", "indices", "indptr", "shape")}
        if key in lower:
            if any(parts.values()):
                raise ModelImportError(
                    f"{source}: {name} is stored both dense and as CSR parts; keep one"
                )
            raw[name] = arrays[lower[key]]
        elif any(parts.values()):
            missing = [f"{name}_{p}" for p, k in parts.items() if k is None]
            if missing:
                raise ModelImportError(
                    f"{source}: sparse {name} needs {name}_data, {name}_indices, "
                    f"{name}_indptr, {name}_shape; missing {', '.join(missing)}"
                )
            shape = tuple(int(v) for v in np.asarray(arrays[parts["shape"]]).ravel())
            try:
                raw[name] = sp.csr_matrix(
                    (arrays[parts["data"]], arrays[parts["indices"]], arrays[parts["indptr"]]),
                    shape=shape,
                )
            except ValueError as exc:
                raise ModelImportError(f"{source}: CSR parts of {name} are invalid: {exc}") from exc
    for key in _NAME_KEYS:
        if key in lower:
            raw[key] = [str(v) for v in np.asarray(arrays[lower[key]]).ravel()]
    return raw, source


# ----------------------------------------------------------------------------- validation


def _real_matrix(name: str, value: Any, source: str) -> np.ndarray | sp.csr_matrix:
    if sp.issparse(value):
        mat = sp.csr_matrix(value)
        values = mat.data
    else:
        mat = np.asarray(value)
        values = mat
    if mat.dtype == object or mat.dtype.kind not in "biufc":
        raise ModelImportError(f"{source}: {name} must be numeric, got dtype {mat.dtype}")
    if np.iscomplexobj(values):
        raise ModelImportError(f"{source}: {name} is complex; only real models are supported")
    if not np.all(np.isfinite(values)):
        bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
        raise ModelImportError(f"{source}: {name} has {bad} non-finite entries (NaN or Inf)")
    return mat.astype(float)


def _shaped(name: str, mat, expected: tuple[int | None, int | None], source: str, hint: str):
    """Orient 0-d/1-d arrays and check the shape; ``None`` in ``expected`` is free."""
    if not sp.issparse(mat):
        if mat.ndim == 0:
            mat = mat.reshape(1, 1)
        elif mat.ndim == 1:
            rows, cols = expected
            as_row = rows == 1 or (rows is None and cols is not None)
            mat = mat.reshape(1, -1) if as_row else mat.reshape(-1, 1)
        elif mat.ndim != 2:
            raise ModelImportError(f"{source}: {name} must be a matrix, got shape {mat.shape}")
    ok = all(e is None or e == g for e, g in zip(expected, mat.shape, strict=True))
    if not ok:
        want = " x ".join("any" if e is None else str(e) for e in expected)
        raise ModelImportError(
            f"{source}: {name} has shape {mat.shape[0]} x {mat.shape[1]}, expected {want} ({hint})"
        )
    return mat


def _columns(name: str, cols: Sequence[int], m_full: int, source: str) -> list[int]:
    out = []
    for j in cols:
        if isinstance(j, (bool, np.bool_)) or not isinstance(j, (int, np.integer)):
            raise ModelImportError(f"{name} must hold integer column indices of B, got {j!r}")
        if not 0 <= int(j) < m_full:
            raise ModelImportError(
                f"{name}: column {int(j)} is out of range; B in {source} has {m_full} columns "
                f"(valid 0..{m_full - 1})"
            )
        out.append(int(j))
    if len(set(out)) != len(out):
        raise ModelImportError(f"{name} has repeated columns: {out}")
    return out


def _assemble(
    raw: dict[str, Any],
    source: str,
    *,
    sign: str,
    input_cols: Sequence[int] | None,
    disturbance_cols: Sequence[int] | None,
    identity_e: bool,
) -> DescriptorSystem:
    required = ("A", "B", "C") if identity_e else ("E", "A", "B", "C")
    missing = [k for k in required if k not in raw]
    if missing:
        raise ModelImportError(
            f"{source}: missing required matrix {', '.join(missing)} "
            f"(need {', '.join(required)}; optional Bw, D, Dw)"
        )
    mats = {k: _real_matrix(k, raw[k], source) for k in _MATRICES if k in raw}
    A = mats["A"]
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ModelImportError(f"{source}: A must be square, got shape {A.shape}")
    n = A.shape[0]
    if "E" not in mats:
        log.info("%s: no E given, using E = I (n = %d)", source, n)
        mats["E"] = sp.identity(n, format="csr")
    E = _shaped("E", mats["E"], (n, n), source, f"n x n with n = {n} the size of A")
    B = _shaped("B", mats["B"], (n, None), source, f"n x m with n = {n} the size of A")
    C = _shaped("C", mats["C"], (None, n), source, f"p x n with n = {n} the size of A")
    B, C = _dense(B), _dense(C)
    m_full, p = B.shape[1], C.shape[0]
    D = np.zeros((p, m_full))
    if "D" in mats:
        D = _dense(_shaped("D", mats["D"], (p, m_full), source, "outputs x columns of B"))
    Bw = Dw = None
    if "Bw" in mats:
        Bw = _dense(_shaped("Bw", mats["Bw"], (n, None), source, f"n x q with n = {n}"))
    if "Dw" in mats:
        if Bw is None:
            raise ModelImportError(f"{source}: Dw is given without Bw")
        q = Bw.shape[1]
        Dw = _dense(_shaped("Dw", mats["Dw"], (p, q), source, "outputs x columns of Bw"))
    names = {k: list(raw.get(k, [])) for k in _NAME_KEYS}
    if names["input_names"] and len(names["input_names"]) != m_full:
        raise ModelImportError(
            f"{source}: input_names has {len(names['input_names'])} entries, expected {m_full} "
            "(columns of B)"
        )

    if input_cols is not None or disturbance_cols is not None:
        dcols = _columns("disturbance_cols", disturbance_cols or [], m_full, source)
        if input_cols is None:
            icols = [j for j in range(m_full) if j not in dcols]
        else:
            icols = _columns("input_cols", input_cols, m_full, source)
        overlap = sorted(set(icols) & set(dcols))
        if overlap:
            raise ModelImportError(f"columns {overlap} are in both input_cols and disturbance_cols")
        if not icols:
            raise ModelImportError(
                f"no control inputs left: every column of B in {source} is a disturbance"
            )
        if dcols:
            if Bw is not None:
                raise ModelImportError(
                    f"{source} already has Bw; disturbance_cols would define it a second time"
                )
            Bw, Dw = B[:, dcols], D[:, dcols]  # D's disturbance columns are their Dw
            if names["input_names"] and not names["disturbance_names"]:
                names["disturbance_names"] = [names["input_names"][j] for j in dcols]
        B, D = B[:, icols], D[:, icols]
        if names["input_names"]:
            names["input_names"] = [names["input_names"][j] for j in icols]

    if sign not in ("+", "-"):
        raise ModelImportError(
            f"sign must be '+' (E x' = A x + B u) or '-' (E x' = -A x + B u), got {sign!r}"
        )
    A = sp.csr_matrix(A)
    if sign == "-":
        A = -A
    try:
        return DescriptorSystem(E=E, A=A, B=B, C=C, Bw=Bw, D=D, Dw=Dw, **names)
    except SystemShapeError as exc:
        raise ModelImportError(f"{source}: {exc}") from exc


def _dense(mat) -> np.ndarray:
    return np.asarray(mat.toarray() if sp.issparse(mat) else mat, dtype=float)


# ----------------------------------------------------------------------------- public API


def load_descriptor_system(
    path: str | os.PathLike,
    *,
    fmt: str | None = None,
    sign: str = "+",
    input_cols: Sequence[int] | None = None,
    disturbance_cols: Sequence[int] | None = None,
    eliminate_algebraic: bool = True,
    max_algebraic: int = MAX_ALGEBRAIC,
) -> DescriptorSystem:
    """Read ``E x' = A x + B u + Bw w, y = C x + D u + Dw w`` from ``path`` (module doc).

    ``fmt``: ``"mat"``, ``"mtx"`` or ``"npz"`` (default: from the extension; a
    directory is MatrixMarket).  ``sign="-"`` reads ``E x' = -A x + B u``.
    ``input_cols``/``disturbance_cols`` split the columns of ``B`` (and ``D``) into
    control inputs and disturbances.  Supported ``E``: nonsingular of any structure,
    or singular of index 1 with its algebraic equations as zero rows, which are
    eliminated with :func:`~offline.model_import.algebraic.split_algebraic` when
    ``eliminate_algebraic`` is true (logged).  Higher index, or a singular ``E``
    without zero rows, raises :class:`ModelImportError`.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"model file {path} does not exist")
    if fmt is None:
        suffix = path.suffix.lower()
        if path.is_dir() or suffix == ".mtx":
            kind = "mtx"
        elif suffix in (".mat", ".npz"):
            kind = suffix[1:]
        else:
            raise ModelImportError(
                f"cannot tell the format of {path} from its extension {suffix or '(none)'!r}: "
                "expected .mat, .npz, .mtx or a directory of .mtx files, or pass fmt="
            )
    else:
        kind = _FORMATS.get(fmt.lower().lstrip("."))
        if kind is None:
            raise ModelImportError(f"fmt must be one of 'mat', 'mtx', 'npz', got {fmt!r}")
    reader: dict[str, Callable[[Path], tuple[dict[str, Any], str]]] = {
        "mat": _read_mat,
        "mtx": _read_mtx,
        "npz": _read_npz,
    }
    raw, source = reader[kind](path)
    sys = _assemble(
        raw,
        source,
        sign=sign,
        input_cols=input_cols,
        disturbance_cols=disturbance_cols,
        identity_e=kind == "mtx",
    )
    try:
        return _handle_singular_e(sys, source, eliminate_algebraic, max_algebraic)
    except ModelImportError as exc:
        raise ModelImportError(f"{source}: {exc}") from exc


def _handle_singular_e(
    sys: DescriptorSystem, source: str, eliminate: bool, max_algebraic: int
) -> DescriptorSystem:
    structure = algebraic_structure(sys)
    if structure.n_algebraic == 0:
        split_algebraic(sys)  # raises if E is singular without zero rows
        log.info("%s: n = %d, m = %d, p = %d, nonsingular E", source, sys.n, sys.m, sys.p)
        return sys
    if not eliminate:
        log.warning(
            "%s: E is singular (%d algebraic equations) and eliminate_algebraic=False: "
            "returning the descriptor system unchanged",
            source,
            structure.n_algebraic,
        )
        return sys
    reduced = split_algebraic(sys, max_algebraic=max_algebraic)
    log.info(
        "%s: E singular; eliminated %d algebraic variables (index 1), n = %d -> %d%s",
        source,
        structure.n_algebraic,
        sys.n,
        reduced.n,
        ""
        if structure.cols.size == structure.n_algebraic
        else " (zero rows without matching zero columns: state x[N] + G u, feed-through D)",
    )
    return reduced


def save_descriptor_npz(sys: DescriptorSystem, path: str | os.PathLike) -> None:
    """Write ``sys`` in the ``.npz`` layout that :func:`load_descriptor_system` reads.

    ``E`` and ``A`` are stored as CSR parts, ``B``, ``C``, ``D`` (and ``Bw``, ``Dw``) dense,
    names as string arrays; the file appears atomically.
    """
    path = Path(path)
    if path.suffix.lower() != ".npz":
        raise ValueError(f"save_descriptor_npz: path must end in .npz, got {path}")
    arrays: dict[str, np.ndarray] = {}
    for name in ("E", "A"):
        mat = sp.csr_matrix(getattr(sys, name))
        arrays[f"{name}_data"] = mat.data
        arrays[f"{name}_indices"] = mat.indices
        arrays[f"{name}_indptr"] = mat.indptr
        arrays[f"{name}_shape"] = np.asarray(mat.shape, dtype=np.int64)
    arrays["B"], arrays["C"], arrays["D"] = sys.B, sys.C, sys.D
    if sys.Bw is not None:
        arrays["Bw"], arrays["Dw"] = sys.Bw, sys.Dw
    for key in _NAME_KEYS:
        values = list(getattr(sys, key))
        if values:
            arrays[key] = np.asarray(values, dtype=str)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
