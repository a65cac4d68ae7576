"""The full order model (paper eqs. 5-6) assembled from the linear CFD operators.

State ``x^f = [dxi, dxi_dot, dw]`` (3 + 3 + n_CFD), input ``u = [dT_c, dM_c]``,
disturbance ``d = [d_x, d_z, d_theta]``, output ``y^f = [dxi, dxi_dot]``.  In descriptor
form nothing is inverted::

    E^f = diag(I_3, M, A0)
    A^f_E = [[ 0,    I,    0 ],
             [ E0,   E1,   P0],
             [-G0,  -C0,  -H0]]      B^f_E = [0; B0; 0],  B^f_d,E = [0; D0; 0]

and ``A^f = (E^f)^{-1} A^f_E`` is eq. (5) (plus the rate term ``M^-1 E1`` of our
parasite-drag model, see :mod:`offline.cfd.linearise`).  Both forms are sparse.

The fluid subsystem that balanced truncation reduces (paper III.E, V.A) is
``A0 dw' = -H0 dw - [G0 C0] [dxi; dxi_dot]`` with output ``P0 dw``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from offline.cfd.linearise import LinearAeroModel
from offline.shift_threads import map_shifts
from rompc_core.sparse_lu import BorderedLU
from rompc_core.systems import DescriptorSystem
from rompc_core.vehicle import DISTURBANCES, INPUTS, N_RIGID, RIGID_STATES


def assemble_fom(model: LinearAeroModel) -> DescriptorSystem:
    """The coupled rigid-body/fluid FOM in descriptor form (see module docstring)."""
    n = model.n_cfd
    z3 = sp.csr_matrix((3, 3))
    a = sp.bmat(
        [
            [z3, sp.eye(3), sp.csr_matrix((3, n))],
            [sp.csr_matrix(model.E0), sp.csr_matrix(model.E1), sp.csr_matrix(model.P0)],
            [sp.csr_matrix(-model.G0), sp.csr_matrix(-model.C0), -model.H0],
        ],
        format="csr",
    )
    e = sp.block_diag([sp.eye(3), sp.csr_matrix(model.M), sp.diags(model.A0)], format="csr")
    b = np.zeros((N_RIGID + n, 2))
    b[3:6] = model.B0
    bw = np.zeros((N_RIGID + n, 3))
    bw[3:6] = model.D0
    c = np.zeros((N_RIGID, N_RIGID + n))
    c[:, :N_RIGID] = np.eye(N_RIGID)
    return DescriptorSystem(
        E=e,
        A=a,
        B=b,
        C=c,
        Bw=bw,
        input_names=list(INPUTS),
        output_names=list(RIGID_STATES),
        disturbance_names=list(DISTURBANCES),
    )


def standard_form(sys: DescriptorSystem) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """``(E^{-1} A, E^{-1} B, E^{-1} Bw)`` for a block-diagonal invertible ``E`` (sparse).

    Only for the FOM, whose ``E = diag(I, M, A0)`` is inverted block by block without
    fill; raises ``ValueError`` if ``E`` is not of that kind.
    """
    e = sys.E.tocsr()
    offdiag = e - sp.diags(e.diagonal())
    if offdiag.nnz and abs(offdiag).max() > 0.0:
        # the mass matrix block may be full 3 x 3: invert the leading 6 x 6 densely
        head = e[:N_RIGID, :N_RIGID].toarray()
        tail = e[N_RIGID:, N_RIGID:]
        if (
            e[:N_RIGID, N_RIGID:].nnz
            or e[N_RIGID:, :N_RIGID].nnz
            or (tail - sp.diags(tail.diagonal())).nnz
        ):
            raise ValueError("standard_form: E must be diag(dense 6 x 6, diagonal)")
        inv = sp.block_diag(
            [sp.csr_matrix(np.linalg.inv(head)), sp.diags(1.0 / tail.diagonal())], format="csr"
        )
    else:
        diag = e.diagonal()
        if np.any(diag == 0.0):
            raise ValueError("standard_form: E is singular")
        inv = sp.diags(1.0 / diag)
    bw = None if sys.Bw is None else inv @ sys.Bw
    return (inv @ sys.A).tocsr(), inv @ sys.B, bw


def fluid_subsystem(model: LinearAeroModel) -> DescriptorSystem:
    """Fluid part for balanced truncation: inputs ``[dxi, dxi_dot]``, output ``P0 dw``."""
    return DescriptorSystem(
        E=sp.diags(model.A0),
        A=-model.H0,
        B=-np.hstack([model.G0, model.C0]),
        C=model.P0,
        input_names=list(RIGID_STATES),
        output_names=["f_x", "f_z", "M_aero"],
    )


def rightmost_eigenvalues(
    a: sp.spmatrix,
    order: np.ndarray,
    shifts: tuple[float, ...] = (0.5, 0.01, -3.0),
    k: int = 8,
    n_head: int = N_RIGID,
    workers: int = 3,
) -> np.ndarray:
    """Eigenvalues of sparse ``a`` nearest each shift (shift-invert), by decreasing real part.

    ``a`` is FOM-shaped: ``n_head`` dense-coupled leading unknowns, then the grid
    block in the fluid ``order`` (:class:`BorderedLU` does the shifted solves).  The FOM's two position
    states are pure integrators (the loads do not depend on where the wing is), so
    two eigenvalues are exactly zero; the real shift 0.5 finds any slightly unstable
    rigid-body mode first (a shift of exactly 0 would be singular).  Real shifts
    keep the factorisations real (SuperLU's complex LU is about 20 times slower
    here); the eigenvalues nearest a real shift include the complex pairs of the
    slow rigid-body/fluid modes. The shifts run in up to ``workers`` threads
    (:func:`offline.shift_threads.map_shifts`).
    """
    n = a.shape[0]

    def near(sigma: float) -> np.ndarray:
        lu = BorderedLU(a - sigma * sp.eye(n), order, n_head=n_head)
        opinv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
        return spla.eigs(
            a, k=k, sigma=sigma, which="LM", OPinv=opinv, return_eigenvectors=False, tol=1e-9,
            rng=np.random.default_rng(0),  # ARPACK's start vector, seeded
        )  # fmt: skip

    lam = np.concatenate(map_shifts(near, shifts, n, workers))
    lam = lam[lam.imag >= -1e-9 * np.maximum(np.abs(lam), 1.0)]
    lam = np.unique(np.round(lam, 7))
    return lam[np.argsort(-lam.real)]
