"""Import your own linear model: descriptor systems from MATLAB, MatrixMarket or ``.npz``.

The pipeline's one model type is :class:`~rompc_core.systems.DescriptorSystem`,

    E x' = A x + B u + Bw w,      y = C x + D u + Dw w,

with ``E``, ``A`` sparse and ``B``, ``C``, ``Bw``, ``D``, ``Dw`` dense.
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
    Keys ``E``, ``A``, ``B``, ``C`` and optionally ``Bw``, ``D``, ``Dw``.  Any matrix may be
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
is the remaining columns.  ``D``'s disturbance columns become the disturbances' own
feed-through ``Dw`` (a file may also give ``Bw`` and ``Dw`` directly); a file that
already has ``Bw`` cannot also use ``disturbance_cols``.

Singular E (algebraic equations)
--------------------------------
Supported: nonsingular ``E`` of any structure, and singular ``E`` of index 1 whose
algebraic equations are zero rows of ``E`` (boundary conditions, constraints), with or
without matching zero columns: :mod:`offline.model_import.algebraic` eliminates them
exactly, with the feed-throughs ``D``, ``Dw`` that inputs and disturbances entering
the algebraic rows produce.  Not supported (a clear :class:`ModelImportError`): higher
index (the zero rows fix more than as many unknowns, e.g. the pressure of an
incompressible flow) and a singular ``E`` without zero rows.

:func:`load_descriptor_system` never reduces silently: with
``eliminate_algebraic=True`` (the default) it eliminates a supported algebraic part
and logs what it did; with ``False`` it returns the singular system unchanged
(a warning is logged).  :func:`is_index_one` tells whether a system is in the
supported class; :func:`offline.reduction.transfer_function` evaluates
``G(s) = C (sE - A)^{-1} B + D`` so you can check an import against your own code.

Singularity (of ``E`` and the blocks of the elimination) is judged by a sparse LU of
the row-equilibrated matrix, then a pivot-ratio test at machine precision.  A
nonsingular but extremely ill-conditioned block is accepted; an exactly or
numerically singular one is refused.  The same text, with examples, is in
``docs/model_import.md``.
"""

from offline.model_import.algebraic import (
    MAX_ALGEBRAIC,
    AlgebraicStructure,
    algebraic_structure,
    is_index_one,
    split_algebraic,
)
from offline.model_import.errors import ModelImportError
from offline.model_import.readers import load_descriptor_system, save_descriptor_npz

__all__ = [
    "MAX_ALGEBRAIC",
    "AlgebraicStructure",
    "ModelImportError",
    "algebraic_structure",
    "is_index_one",
    "load_descriptor_system",
    "save_descriptor_npz",
    "split_algebraic",
]
