"""The error system of eq. (17) on the full-size sparse FOM.

With ``e = x^f - V x_bar`` (reduction and tracking error) and ``delta = x_hat - x_bar``
(control error; the paper calls it d), the FOM, the estimator (15), the nominal ROM
(12) and the control law (16) give::

    eps' = A_eps eps + B_eps r + G_eps omega,   eps = [e; delta], r = [x_bar; u_bar],
                                                omega = [d; v]
    A_eps = [[A^f,    B^f K              ],
             [L C^f,  A^r + B^r K - L C^r]]
    B_eps = [[A^f V - V A^r,  B^f - V B^r],
             [0,              0          ]]
    G_eps = [[B^f_d, 0],
             [0,     L]]

(``C^r = C^f V`` cancels the x_bar term of the delta equation.  The derivation needs
no property of the projection, so B_eps is assembled as ``A^f V - V A^r`` for any
lift V; with ``W^T V = I`` this is ``P_perp A^f V`` as in the paper, and with the
static correction of :mod:`offline.rom` it is the same formula with the corrected V.)  A_eps is sparse: ``B^f K`` and
``L C^f`` touch only the six rigid-body rows/columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from offline.fom import rightmost_eigenvalues
from offline.rom import ReducedOrderModel
from rompc_core.vehicle import N_RIGID


@dataclass
class ErrorSystem:
    A: sp.csr_matrix  # (n^f + n) x (n^f + n)
    B: np.ndarray  # (n^f + n) x (n + m)
    G: np.ndarray  # (n^f + n) x (3 + 6)
    n_full: int
    n_rom: int


def assemble_error_system(
    a_std: sp.spmatrix,
    b_std: np.ndarray,
    bw_std: np.ndarray,
    c: np.ndarray,
    rom: ReducedOrderModel,
    k: np.ndarray,
    lgain: np.ndarray,
) -> ErrorSystem:
    nf = a_std.shape[0]
    n = rom.n
    a_rom = rom.Ar + rom.Br @ k - lgain @ rom.Cr
    a_eps = sp.bmat(
        [
            [sp.csr_matrix(a_std), sp.csr_matrix(b_std @ k)],
            [sp.csr_matrix(lgain @ c), sp.csr_matrix(a_rom)],
        ],
        format="csr",
    )
    av = rom.basis_times(sp.csr_matrix(a_std))
    vb = rom.lift_matrix(rom.Br)
    va = rom.lift_matrix(rom.Ar)
    b_eps = np.zeros((nf + n, n + b_std.shape[1]))
    b_eps[:nf, :n] = av - va
    b_eps[:nf, n:] = b_std - vb
    g_eps = np.zeros((nf + n, bw_std.shape[1] + lgain.shape[1]))
    g_eps[:nf, : bw_std.shape[1]] = bw_std
    g_eps[nf:, bw_std.shape[1] :] = lgain
    return ErrorSystem(A=a_eps, B=b_eps, G=g_eps, n_full=nf, n_rom=n)


def head_first_permutation(err: ErrorSystem) -> np.ndarray:
    """Order ``[e_rigid, delta, e_fluid]``: the fluid block last for :class:`BorderedLU`."""
    nf, n = err.n_full, err.n_rom
    return np.concatenate([np.arange(N_RIGID), nf + np.arange(n), np.arange(N_RIGID, nf)])


def error_system_eigenvalues(
    err: ErrorSystem, order: np.ndarray, shifts: tuple[float, ...] = (0.5, 0.0, -3.0), k: int = 8
) -> np.ndarray:
    """Rightmost eigenvalues of the full-size A_eps near real shifts (shift-invert).

    A_eps, unlike the FOM, has no integrators when K and L stabilise the loop, so
    the shift 0 is admissible; a singular shift raises, which itself means an
    eigenvalue at the shift.
    """
    perm = head_first_permutation(err)
    a = err.A[perm][:, perm].tocsr()
    return rightmost_eigenvalues(a, order, shifts, k, n_head=N_RIGID + err.n_rom)
