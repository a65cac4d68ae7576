"""Import your own linear model: descriptor systems from MATLAB, MatrixMarket or ``.npz``.

The pipeline's one model type is :class:`~rompc_core.systems.DescriptorSystem`,

    E x' = A x + B u + Bw w,      y = C x + D u,

with ``E``, ``A`` sparse and ``B``, ``C``, ``Bw``, ``D`` dense.
:func:`load_descriptor_system` reads such a model from a file written by your own
CFD (or any other) code, checks it, and hands back a ``DescriptorSystem`` that the
reductor and the rest of the pipeline take like our own FOM.  Any number of inputs
and outputs is fine, and ``E`` may have any sparsity pattern (it need not be
diagonal or symmetric).

Formats (picked from the extension, or forced with ``fmt="mat" | "mtx" | "npz"``)
--------------------------------------------------------------------------------

``.mat`` (MATLAB v4/v6/v7, read with :func:`scipy.io.loadmat`)
    Either *top-level variables* ``E``, ``A``, ``B``, ``C`` and optionally ``Bw``
    and ``D`` (names are case-insensitive; sparse or full), or the
    *SuiteSparse/Oberwolfach model-reduction layout*: a struct ``Problem`` with
    ``Problem.A`` and ``Problem.aux.E``, ``Problem.aux.B``, ``Problem.aux.C``
    (optionally ``Problem.aux.Bw``, ``Problem.aux.D``), as in the files of the
    SuiteSparse Matrix Collection's model-reduction problems.  Other fields
    (``title``, ``name``, ``Problem.b``, ...) are ignored; ``Problem.b`` is the
    collection's right-hand side and is *not* taken for ``B``.  Top-level ``A``
    wins over ``Problem`` when both exist.  MATLAB ``-v7.3`` files are HDF5 and
    cannot be read by ``loadmat``: re-save them with ``save(file, ..., '-v7')`` or
    export to ``.npz`` / MatrixMarket (a clear error says so).

MatrixMarket (``.mtx``, read with :func:`scipy.io.mmread`)
    One matrix per file.  ``path`` may be

    * a directory holding ``A.mtx``, ``B.mtx``, ``C.mtx`` and optionally
      ``E.mtx``, ``Bw.mtx``, ``D.mtx``;
    * a file ``<prefix>A.mtx`` (e.g. ``wing_A.mtx``): its siblings are
      ``<prefix>E.mtx``, ``<prefix>B.mtx``, ``<prefix>C.mtx``, ``<prefix>Bw.mtx``,
      ``<prefix>D.mtx``;
    * the SuiteSparse MatrixMarket layout: a file ``<name>.mtx`` (not ending in
      ``A.mtx``) holding ``A`` with siblings ``<name>_E.mtx``, ``<name>_B.mtx``,
      ``<name>_C.mtx``, ... , or the directory ``<name>/`` that the collection's
      ``<name>.tar.gz`` unpacks to (it holds ``<name>.mtx``).

    Sibling names are matched case-insensitively.  ``E`` is optional in this
    format only: without an ``E`` file, ``E = I`` (logged).

``.npz`` (:func:`numpy.load`, no pickles)
    Keys ``E``, ``A``, ``B``, ``C`` and optionally ``Bw``, ``D``.  Any matrix may be
    a dense array or stored sparse as its CSR parts ``<name>_data``,
    ``<name>_indices``, ``<name>_indptr``, ``<name>_shape``; optional string
    arrays ``input_names``, ``output_names``, ``disturbance_names``.
    :func:`save_descriptor_npz` writes exactly this layout (``E``, ``A`` sparse),
    atomically.

One-dimensional arrays are read as a column for ``B``/``Bw``, a row for ``C``;
a scalar ``D`` is a 1 x 1 matrix.  Values must be real and finite.

Sign convention
---------------
The pipeline uses ``E x' = A x + B u``.  Many benchmarks (e.g. FEM heat transfer
in the Oberwolfach collection) are stored as ``E x' = -A x + B u`` with a positive
(semi)definite ``A``: pass ``sign="-"`` and ``A`` is negated on import (only
``A``; ``E``, ``B``, ``C``, ``D`` are taken as they are).

Inputs and disturbances
-----------------------
Files often hold every input column in one ``B``.  ``input_cols`` (indices of
``B``'s columns that are control inputs) and ``disturbance_cols`` (columns that
are disturbances ``w`` and become ``Bw``) split it; if only one is given the other
is the remaining columns.  The model has no disturbance feed-through (``y = C x +
D u``), so ``D`` must be zero in the disturbance columns, and a file that already
has ``Bw`` cannot also use ``disturbance_cols``.

Singular E (algebraic equations)
--------------------------------
A user's CFD model often carries boundary conditions or constraints as algebraic
rows (zero rows of ``E``).  What is supported:

* **nonsingular E** of any structure: taken as is;
* **singular E of index 1 whose algebraic part is structurally identifiable**:
  the rows ``R`` of ``E`` that are entirely zero are the algebraic equations, the
  columns ``K`` of ``E`` that are entirely zero are the algebraic variables, and
  ``|R| = |K|`` with ``E11 = E[not R, not K]`` nonsingular, i.e. after a row and a
  column permutation ``E = [[E11, 0], [0, 0]]`` (usually ``R = K``: the boundary
  values are both the variables and the equations, but any pairing works).  The
  system is index 1 iff ``A22 = A[R, K]`` is nonsingular, checked with a sparse
  LU.  :func:`split_algebraic` then eliminates
  ``x2 = -A22^{-1} (A21 x1 + B2 u + Bw2 w)`` and returns
  ``E11 x1' = (A11 - A12 A22^{-1} A21) x1 + (B1 - A12 A22^{-1} B2) u
  + (Bw1 - A12 A22^{-1} Bw2) w``, ``y = (C1 - C2 A22^{-1} A21) x1
  + (D - C2 A22^{-1} B2) u`` (note the new feed-through), whose state is
  ``x[not K]`` in the original order.  The transfer function is unchanged.
  ``A22^{-1} A21`` is formed with LU solves on the nonzero columns of ``A21``,
  which is cheap when the algebraic block is small (at most ``max_algebraic`` =
  20,000 rows by default).

Not supported (a clear error, :class:`ModelImportError`): higher index (``A22``
singular, e.g. incompressibility/pressure constraints of index 2), a singular
``E`` without that zero-row/zero-column structure (e.g. a rank-deficient dense
block, or zero rows without matching zero columns), and disturbances that reach
the output through the algebraic part (``C2 A22^{-1} Bw2 != 0``).

:func:`load_descriptor_system` never reduces silently: with
``eliminate_algebraic=True`` (the default) it eliminates a supported algebraic part
and logs what it did; with ``False`` it returns the singular system unchanged
(a warning is logged).  :func:`is_index_one` tells whether a system is in the
supported class; :func:`transfer_function` evaluates ``G(s) = C (sE - A)^{-1} B + D``
so you can check an import against your own code.

Singularity (of ``E``, ``E11``, ``A22``) is judged by a sparse LU of the
row-equilibrated matrix: structural rank first, then a pivot-ratio test at machine
precision.  A nonsingular but extremely ill-conditioned block is accepted; an
exactly or numerically singular one is refused.  The same text, with an example,
is in ``docs/model_import.md``.
"""

from __future__ import annotations

import logging
import os
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.io.matlab import MatReadError

from rompc_core.files import atomic_path
from rompc_core.systems import DescriptorSystem, SystemShapeError

log = logging.getLogger(__name__)

MAX_ALGEBRAIC = 20000
_MATRICES = ("E", "A", "B", "C", "Bw", "D")
_NAME_KEYS = ("input_names", "output_names", "disturbance_names")
_FORMATS = {"mat": "mat", "mtx": "mtx", "matrixmarket": "mtx", "npz": "npz"}
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


class ModelImportError(ValueError):
    """An imported model cannot be read or is outside what is supported."""


# ----------------------------------------------------------------------------- readers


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
            f"(need {', '.join(required)}; optional Bw, D)"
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
    Bw = None
    if "Bw" in mats:
        Bw = _dense(_shaped("Bw", mats["Bw"], (n, None), source, f"n x q with n = {n}"))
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
            if np.any(D[:, dcols] != 0):
                raise ModelImportError(
                    f"{source}: D is nonzero in disturbance columns {dcols}; disturbance "
                    "feed-through to y is not supported (y = C x + D u)"
                )
            Bw = B[:, dcols]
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
        return DescriptorSystem(E=E, A=A, B=B, C=C, Bw=Bw, D=D, **names)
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
    """Read ``E x' = A x + B u + Bw w, y = C x + D u`` from ``path`` (see the module doc).

    ``fmt``: ``"mat"``, ``"mtx"`` or ``"npz"`` (default: from the extension; a
    directory is MatrixMarket).  ``sign="-"`` reads ``E x' = -A x + B u``.
    ``input_cols``/``disturbance_cols`` split the columns of ``B`` into control
    inputs and disturbances.  Supported ``E``: nonsingular of any structure, or
    singular of index 1 with structurally identifiable algebraic variables (zero
    rows and zero columns of ``E``), which is eliminated with :func:`split_algebraic`
    when ``eliminate_algebraic`` is true (logged).  Higher index, or singular ``E``
    without that structure, raises :class:`ModelImportError`.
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
        _check_structure(sys, structure)  # raises if E is singular without structure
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
        "%s: E singular; eliminated %d algebraic variables (index 1), n = %d -> %d",
        source,
        structure.n_algebraic,
        sys.n,
        reduced.n,
    )
    return reduced


def save_descriptor_npz(sys: DescriptorSystem, path: str | os.PathLike) -> None:
    """Write ``sys`` in the ``.npz`` layout that :func:`load_descriptor_system` reads.

    ``E`` and ``A`` are stored as CSR parts, ``B``, ``C``, ``D`` (and ``Bw``) dense,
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
        arrays["Bw"] = sys.Bw
    for key in _NAME_KEYS:
        values = list(getattr(sys, key))
        if values:
            arrays[key] = np.asarray(values, dtype=str)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)


# ----------------------------------------------------------------------------- singular E


@dataclass(frozen=True)
class AlgebraicStructure:
    """Zero rows (algebraic equations) and zero columns (algebraic variables) of E."""

    rows: np.ndarray
    cols: np.ndarray

    @property
    def n_algebraic(self) -> int:
        return int(max(self.rows.size, self.cols.size))


def algebraic_structure(sys: DescriptorSystem) -> AlgebraicStructure:
    """Find the entirely zero rows and columns of ``E`` (explicit zeros ignored)."""
    E = sp.csr_matrix(sys.E, copy=True)
    E.eliminate_zeros()
    rows = np.flatnonzero(np.diff(E.indptr) == 0)
    cols = np.flatnonzero(np.bincount(E.indices, minlength=E.shape[1]) == 0)
    return AlgebraicStructure(rows=rows, cols=cols)


def _lu_solver(M: sp.spmatrix) -> Callable[[np.ndarray], np.ndarray] | None:
    """Solver for ``M z = b`` from a row-equilibrated sparse LU, or None if singular."""
    M = sp.csr_matrix(M)
    n = M.shape[0]
    if n == 0:
        return lambda b: np.zeros((0,) + np.shape(b)[1:])
    # no structural_rank pre-check: scipy's matching stalls on some real mesh patterns
    # (10k-1M states); SuperLU itself reports a structurally singular M as exactly singular
    rmax = np.asarray(abs(M).max(axis=1).todense()).ravel()
    if np.any(rmax == 0):
        return None
    scale = 1.0 / rmax
    try:
        lu = spla.splu(sp.csc_matrix(sp.diags(scale) @ M))
    except RuntimeError:  # "Factor is exactly singular"
        return None
    pivots = np.abs(lu.U.diagonal())
    if pivots.min() <= np.finfo(float).eps * n * pivots.max():
        return None

    def solve(b: np.ndarray) -> np.ndarray:
        b = np.asarray(b, dtype=float)
        return lu.solve(scale[:, None] * b if b.ndim == 2 else scale * b)

    return solve


def _check_structure(sys: DescriptorSystem, st: AlgebraicStructure) -> None:
    """Raise unless E is nonsingular or has the supported index-1 structure."""
    explain = (
        "supported: nonsingular E of any structure, or singular E whose algebraic part "
        "is structurally identifiable (zero rows R and zero columns K of E, |R| = |K|, "
        "so that after permutation E = [[E11, 0], [0, 0]] with E11 nonsingular) and of "
        "index 1 (A[R, K] nonsingular)"
    )
    if st.rows.size == 0 and st.cols.size == 0:
        if _lu_solver(sys.E) is None:
            raise ModelImportError(
                "E is singular but has no entirely zero rows or columns, so its algebraic "
                f"part cannot be identified structurally; {explain}. Transform the model so "
                "that the algebraic equations have zero rows in E (or use a nonsingular E)"
            )
        return
    if st.rows.size != st.cols.size:
        raise ModelImportError(
            f"E has {st.rows.size} zero rows (equations {_few(st.rows)}) but "
            f"{st.cols.size} zero columns (variables {_few(st.cols)}): the zero rows are not "
            f"matched by zero columns, so this is not a structural index-1 split; {explain}"
        )
    keep_r = np.setdiff1d(np.arange(sys.n), st.rows)
    keep_c = np.setdiff1d(np.arange(sys.n), st.cols)
    if _lu_solver(sys.E[keep_r][:, keep_c]) is None:
        raise ModelImportError(
            f"E11 (E without its {st.rows.size} zero rows and columns) is singular: index > 1 "
            f"or a singular E that is not structurally separable; {explain}"
        )


def _few(idx: np.ndarray, k: int = 8) -> str:
    head = ", ".join(str(int(i)) for i in idx[:k])
    return f"[{head}{', ...' if idx.size > k else ''}]"


def is_index_one(sys: DescriptorSystem, *, max_algebraic: int = MAX_ALGEBRAIC) -> bool:
    """True if ``E`` is nonsingular, or singular of index 1 in the supported structure."""
    st = algebraic_structure(sys)
    try:
        _check_structure(sys, st)
    except ModelImportError:
        return False
    if st.rows.size == 0:
        return True
    if st.rows.size > max_algebraic:
        return False
    return _lu_solver(sys.A[st.rows][:, st.cols]) is not None


def split_algebraic(
    sys: DescriptorSystem, *, max_algebraic: int = MAX_ALGEBRAIC
) -> DescriptorSystem:
    """Eliminate the algebraic variables of an index-1 descriptor system.

    With ``R``/``K`` the zero rows/columns of ``E`` (see :func:`algebraic_structure`),
    ``x2 = x[K] = -A22^{-1} (A21 x1 + B2 u + Bw2 w)`` is substituted; the result has
    state ``x1 = x[not K]``, ``E11`` and the Schur complements of the module doc
    (including the new feed-through ``D - C2 A22^{-1} B2``) and the same transfer
    function.  A system with nonsingular ``E`` is returned unchanged.
    """
    st = algebraic_structure(sys)
    _check_structure(sys, st)
    k = st.rows.size
    if k == 0:
        return sys
    if k > max_algebraic:
        raise ModelImportError(
            f"the algebraic block has {k} rows, more than max_algebraic = {max_algebraic}; "
            "eliminating it forms A22^{-1} A21 column by column, which is meant for small "
            "algebraic parts (boundary conditions). Raise max_algebraic if memory allows"
        )
    n = sys.n
    r1, r2 = np.setdiff1d(np.arange(n), st.rows), st.rows
    c1, c2 = np.setdiff1d(np.arange(n), st.cols), st.cols
    A = sp.csr_matrix(sys.A)
    A_r1, A_r2 = A[r1], A[r2]
    A11, A12 = A_r1[:, c1], A_r1[:, c2]
    A21, A22 = A_r2[:, c1], A_r2[:, c2]
    solve = _lu_solver(A22)
    if solve is None:
        raise ModelImportError(
            f"index > 1 or singular algebraic block: A22 = A[zero rows of E, zero columns of "
            f"E] ({k} x {k}) is singular, so the algebraic variables {_few(c2)} are not "
            "determined by the algebraic equations (index-1 systems need A22 nonsingular)"
        )
    X = _solve_sparse_columns(solve, A21)  # A22^{-1} A21, sparse k x (n-k)
    C1, C2 = sys.C[:, c1], sys.C[:, c2]
    B2inv = solve(sys.B[r2])
    Ar = sp.csr_matrix(A11 - A12 @ X)
    Br = sys.B[r1] - A12 @ B2inv
    Cr = C1 - np.asarray((X.T @ C2.T).T)
    Dr = sys.D - C2 @ B2inv
    Bwr = None
    if sys.Bw is not None:
        Bw2inv = solve(sys.Bw[r2])
        Bwr = sys.Bw[r1] - A12 @ Bw2inv
        Dw = C2 @ Bw2inv
        scale = np.abs(C2).max(initial=0.0) * np.abs(Bw2inv).max(initial=0.0)
        if np.abs(Dw).max(initial=0.0) > 1e-12 * max(scale, 1e-300):
            raise ModelImportError(
                "disturbances reach the output through the algebraic part "
                "(C2 A22^{-1} Bw2 != 0), i.e. a disturbance feed-through, which the model "
                "y = C x + D u cannot represent"
            )
    return DescriptorSystem(
        E=sys.E[r1][:, c1],
        A=Ar,
        B=Br,
        C=Cr,
        Bw=Bwr,
        D=Dr,
        input_names=list(sys.input_names),
        output_names=list(sys.output_names),
        disturbance_names=list(sys.disturbance_names),
    )


def _solve_sparse_columns(
    solve: Callable[[np.ndarray], np.ndarray], rhs: sp.spmatrix, chunk: int = 256
) -> sp.csr_matrix:
    """``A22^{-1} rhs`` as a sparse matrix, solving only for the nonzero columns."""
    rhs = sp.csc_matrix(rhs)
    nz = np.flatnonzero(np.diff(rhs.indptr))
    rows, cols, vals = [], [], []
    for start in range(0, nz.size, chunk):
        block = nz[start : start + chunk]
        sol = solve(rhs[:, block].toarray())
        i, j = np.nonzero(sol)
        rows.append(i)
        cols.append(block[j])
        vals.append(sol[i, j])
    if not rows:
        return sp.csr_matrix(rhs.shape)
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=rhs.shape
    )
