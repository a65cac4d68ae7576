"""The coupled reduced order model (paper eqs. 7-8) from a reduced fluid basis.

With the fluid bases ``V_cfd``, ``W_cfd`` of balanced truncation of the descriptor
fluid subsystem (``W_cfd^T A0 V_cfd = I``) and the static correction ``T_cfd``
(:mod:`offline.reduction.static_correction`; zero for a plain projection), the full
state is approximated by ``x^f ~ V x`` with the lift

    V = [[I_6, 0], [T_cfd, V_cfd]],        W = diag(I_6, A0 W_cfd)

(``T_cfd`` maps the rigid-body states, the fluid subsystem's inputs, to the
quasi-static fluid response of the truncated modes).  The ROM is the projection

    A^r = W^T A^f V,   B^r = W^T B^f,   B^r_d = W^T B^f_d,   C^r = C^f V = [I_6 0]

with ``A^f`` the standard form of eq. (5).  On the rigid rows this is eq. (4) with
the loads ``P0 (V_cfd x_fluid + T_cfd xi)``; on the fluid rows it is exactly the
balanced-truncation ROM, because ``W_cfd^T A^f_E T_cfd = 0``.  For ``T_cfd = 0``,
``W^T V = I`` and this is eqs. (7)-(8) verbatim; with the correction ``W^T V`` is
not the identity (``W^T V = [[I, 0], [W_cfd^T A0 T, I]]``), which eq. (17) does not
need: the error system is assembled from ``A^f V - V A^r`` directly
(:mod:`offline.synthesis.error_system`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from rompc_core.vehicle import N_RIGID


@dataclass
class ReducedOrderModel:
    """``x' = Ar x + Br u + Bdr d``, ``y = Cr x`` with the bases that define it."""

    Ar: np.ndarray
    Br: np.ndarray
    Bdr: np.ndarray
    Cr: np.ndarray
    V_cfd: np.ndarray
    W_cfd: np.ndarray  # standard-form left fluid basis (A0 W_cfd of the descriptor basis)
    T_cfd: np.ndarray  # static correction, n_CFD x 6 (zeros: plain projection)
    biorthogonality_error: float

    @property
    def n(self) -> int:
        return int(self.Ar.shape[0])

    @property
    def n_fluid(self) -> int:
        return int(self.V_cfd.shape[1])

    def lift(self, x: np.ndarray) -> np.ndarray:
        """``V x``: the full-order state the reduced state stands for."""
        rigid = x[:N_RIGID]
        return np.concatenate([rigid, self.V_cfd @ x[N_RIGID:] + self.T_cfd @ rigid])

    def lift_matrix(self, m: np.ndarray) -> np.ndarray:
        """``V m`` for a dense ``m`` with n rows (n^f x k)."""
        rigid = m[:N_RIGID]
        return np.vstack([rigid, self.V_cfd @ m[N_RIGID:] + self.T_cfd @ rigid])

    def restrict(self, xf: np.ndarray) -> np.ndarray:
        """Reduced coordinates of ``x^f``: rigid part kept, ``W_cfd^T (w - T_cfd xi)``.

        A left inverse of :meth:`lift` (``restrict(lift(x)) = x``).
        """
        rigid = xf[:N_RIGID]
        return np.concatenate([rigid, self.W_cfd.T @ (xf[N_RIGID:] - self.T_cfd @ rigid)])

    def basis_times(self, a: sp.spmatrix) -> np.ndarray:
        """``a V`` for a sparse ``a`` with n^f columns (dense, rows(a) x n)."""
        fluid = a[:, N_RIGID:]
        left = a[:, :N_RIGID].toarray() + fluid @ self.T_cfd
        right = fluid @ self.V_cfd
        return np.hstack([np.asarray(left), np.asarray(right)])

    def basis_dense(self) -> np.ndarray:
        """``V`` as a dense n^f x n matrix (n^f x 26 on the default model: ~2 MB)."""
        nf = N_RIGID + self.V_cfd.shape[0]
        v = np.zeros((nf, self.n))
        v[:N_RIGID, :N_RIGID] = np.eye(N_RIGID)
        v[N_RIGID:, :N_RIGID] = self.T_cfd
        v[N_RIGID:, N_RIGID:] = self.V_cfd
        return v


def couple_rom(
    a_std: sp.spmatrix,
    b_std: np.ndarray,
    bw_std: np.ndarray,
    c: np.ndarray,
    v_cfd: np.ndarray,
    w_cfd_descriptor: np.ndarray,
    cell_areas: np.ndarray,
    t_cfd: np.ndarray | None = None,
) -> ReducedOrderModel:
    """Petrov-Galerkin ROM of the standard-form FOM with the balanced fluid bases."""
    n_f = a_std.shape[0] - N_RIGID
    if v_cfd.shape[0] != n_f or w_cfd_descriptor.shape != v_cfd.shape:
        raise ValueError(
            f"fluid bases must both be {n_f} x r, got V {v_cfd.shape}, W {w_cfd_descriptor.shape}"
        )
    if t_cfd is None:
        t_cfd = np.zeros((n_f, N_RIGID))
    elif t_cfd.shape != (n_f, N_RIGID):
        raise ValueError(f"t_cfd must be {n_f} x {N_RIGID}, got {t_cfd.shape}")
    w_cfd = cell_areas[:, None] * w_cfd_descriptor
    gram = w_cfd.T @ v_cfd
    r = v_cfd.shape[1]
    biorth = float(np.max(np.abs(gram - np.eye(r)))) if r else 0.0
    rom = ReducedOrderModel(
        Ar=np.empty((0, 0)),
        Br=np.empty((0, 0)),
        Bdr=np.empty((0, 0)),
        Cr=np.empty((0, 0)),
        V_cfd=v_cfd,
        W_cfd=w_cfd,
        T_cfd=t_cfd,
        biorthogonality_error=biorth,
    )
    av = rom.basis_times(sp.csr_matrix(a_std))

    def project(m: np.ndarray) -> np.ndarray:
        # W^T m with the fluid block normalised by (W_cfd^T V_cfd)^-1 (= I up to round-off)
        return np.vstack([m[:N_RIGID], np.linalg.solve(gram, w_cfd.T @ m[N_RIGID:])])

    rom.Ar = project(av)
    rom.Br = project(b_std)
    rom.Bdr = project(bw_std)
    rom.Cr = np.hstack([c[:, :N_RIGID], c[:, N_RIGID:] @ v_cfd])
    return rom
