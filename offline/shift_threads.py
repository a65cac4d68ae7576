"""The shifts of a shift-invert eigenvalue search, in threads.

Each shift of :func:`offline.fom.rightmost_eigenvalues` and
:func:`offline.cfd.verify.fluid_eigenvalues` is one sparse LU and an ARPACK run, and
the shifts do not depend on each other.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: above this many unknowns the shifts of an eigenvalue search run one after the other:
#: their factorisations are held at once in threads, and one LU of a model this large
#: takes gigabytes (docs/benchmarks.md, "CFD stage")
THREADED_SHIFTS_MAX_N = 250_000


def map_shifts(near: Callable[[complex], np.ndarray], shifts, n: int, workers: int) -> list:
    """``[near(s) for s in shifts]``, in up to ``workers`` threads while ``n`` (the
    size of each shift's factorisation) is at most :data:`THREADED_SHIFTS_MAX_N`.

    SuperLU's factorisation and solves release the GIL (two factorisations of the
    wing's fluid matrix took 4.72 s in two threads against 9.30 s one after the
    other), and ARPACK (scipy's C port) keeps its state per call; with a seeded start
    vector per call the results do not depend on the threads."""
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    shifts = list(shifts)
    if workers == 1 or len(shifts) == 1 or n > THREADED_SHIFTS_MAX_N:
        return [near(sigma) for sigma in shifts]
    with ThreadPoolExecutor(min(workers, len(shifts))) as pool:
        return list(pool.map(near, shifts))
