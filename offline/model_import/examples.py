"""Two test models from published equations, stored as real FEM/CFD codes store them.

Both are finite-element semi-discretisations (linear elements, consistent mass) whose
Dirichlet boundary values are *algebraic rows*: the row of the mass matrix is zeroed
and the row of the stiffness matrix replaced by the boundary condition, while the
boundary node's *column* of the mass matrix stays (its neighbours' rows keep their
mass coupling to it), and the input enters through those rows only.  That is the
general index-1 form of :mod:`offline.model_import.algebraic` (zero rows of ``E``
without matching zero columns, a feed-through ``D`` after the elimination).
``docs/model_import.md`` ("Test models") gives the equations and parameters.

* :func:`tubular_reactor`: the axial-dispersion model of a tubular reactor with a
  first-order reaction (Danckwerts 1953; Levenspiel, *Chemical Reaction
  Engineering*, ch. 13), dimensionless on ``z in [0, 1]``::

      c_t = c_zz / Pe - c_z - Da c,   c(0, t) = u(t) + w_1(t),   c_z(1, t) = 0,

  with a distributed side feed ``w_2`` (uniform along the reactor).  ``Da < 0`` is an
  autocatalytic (self-accelerating) linearisation: the model then has genuinely
  unstable modes.  Outputs ``[c(1), c(1/2), c(0)]``: the last sees the inlet, so the
  elimination gives it the feed-through ``D = 1`` and ``Dw = [1, 0]``.
* :func:`heat_plate`: heat conduction in a square plate (Carslaw and Jaeger,
  *Conduction of Heat in Solids*, ch. 1) with bilinear elements::

      T_t = alpha (T_xx + T_yy) on (0, 1)^2,   T = u on x = 0 (the heater),
      -k T_n = h T on x = 1 (convective loss),  -k T_n = -w on y = 1 (a heat flux),

  insulated elsewhere.  Outputs: the temperature at three sensors and the mean.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rompc_core.systems import DescriptorSystem


def _p1_1d(n: int, length: float = 1.0) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """Mass, stiffness and convection ``int phi_i phi_j'`` of P1 elements on n cells."""
    h = length / n
    ones = np.ones(n + 1)
    diag = 4.0 * ones
    diag[[0, -1]] = 2.0
    mass = sp.diags([ones[:-1], diag, ones[:-1]], [-1, 0, 1]) * (h / 6.0)
    diag = 2.0 * ones
    diag[[0, -1]] = 1.0
    stiff = sp.diags([-ones[:-1], diag, -ones[:-1]], [-1, 0, 1]) / h
    cdiag = np.zeros(n + 1)
    cdiag[0], cdiag[-1] = -0.5, 0.5
    conv = sp.diags([-0.5 * ones[:-1], cdiag, 0.5 * ones[:-1]], [-1, 0, 1])
    return mass.tocsr(), stiff.tocsr(), conv.tocsr()


def _dirichlet_rows(e: sp.spmatrix, a: sp.spmatrix, nodes: np.ndarray):
    """Zero the rows ``nodes`` of ``E`` and make them ``0 = -x_node + ...`` in ``A``."""
    n = e.shape[0]
    keep = np.ones(n)
    keep[nodes] = 0.0
    mask = sp.diags(keep)
    sel = sp.csr_matrix((np.ones(nodes.size), (nodes, nodes)), shape=(n, n))
    return (mask @ e).tocsr(), (mask @ a - sel).tocsr()


def tubular_reactor(n: int = 400, peclet: float = 5.0, damkohler: float = 0.5) -> DescriptorSystem:
    """The axial-dispersion reactor of the module docstring on ``n`` P1 elements."""
    if n < 4:
        raise ValueError(f"tubular_reactor: n must be >= 4 cells, got {n}")
    mass, stiff, conv = _p1_1d(n)
    a = -(stiff / peclet) - conv - damkohler * mass
    e, a = _dirichlet_rows(mass, a, np.array([0]))
    nodes = n + 1
    b = np.zeros((nodes, 1))
    b[0, 0] = 1.0  # 0 = -c_0 + u + w_1
    side = np.asarray(mass @ np.ones(nodes)).ravel()  # int phi_i: a uniform side feed
    side[0] = 0.0
    bw = np.zeros((nodes, 2))
    bw[0, 0] = 1.0
    bw[:, 1] = side
    c = np.zeros((3, nodes))
    c[0, -1], c[1, n // 2], c[2, 0] = 1.0, 1.0, 1.0
    return DescriptorSystem(
        E=e,
        A=a,
        B=b,
        C=c,
        Bw=bw,
        input_names=["c_in"],
        output_names=["c_out", "c_mid", "c_inlet"],
        disturbance_names=["c_in_disturbance", "side_feed"],
    )


def heat_plate(
    nx: int = 40, ny: int = 40, alpha: float = 1.0, h_loss: float = 2.0, lumped: bool = False
) -> DescriptorSystem:
    """The heated plate of the module docstring on ``nx x ny`` bilinear elements.

    Node ``(i, j)`` (``x = i / nx``, ``y = j / ny``) is unknown ``i (ny + 1) + j``.
    ``lumped``: the row-sum (lumped) mass matrix instead of the consistent one; its
    Dirichlet rows then have matching zero columns and, for the sensors off the heated
    edge, no feed-through.
    """
    if nx < 2 or ny < 2:
        raise ValueError(f"heat_plate: nx, ny must be >= 2, got {nx}, {ny}")
    mx, kx, _ = _p1_1d(nx)
    my, ky, _ = _p1_1d(ny)
    mass = sp.kron(mx, my, format="csr")
    stiff = sp.kron(kx, my) + sp.kron(mx, ky)
    if lumped:
        mass = sp.diags(np.asarray(mass.sum(axis=1)).ravel(), format="csr")
    right = sp.csr_matrix(([1.0], ([nx], [nx])), shape=(nx + 1, nx + 1))
    top = sp.csr_matrix(([1.0], ([ny], [ny])), shape=(ny + 1, ny + 1))
    a = -(alpha * stiff) - h_loss * sp.kron(right, my)  # Robin loss on x = 1
    left = np.arange(ny + 1)  # nodes (0, j)
    e, a = _dirichlet_rows(mass, a, left)
    n = (nx + 1) * (ny + 1)
    b = np.zeros((n, 1))
    b[left, 0] = 1.0
    flux = np.asarray(sp.kron(mx, top) @ np.ones(n)).ravel()  # int_{y=1} phi_i
    flux[left] = 0.0
    bw = flux[:, None]

    def node(x: float, y: float) -> int:
        return round(x * nx) * (ny + 1) + round(y * ny)

    c = np.zeros((4, n))
    for row, (x, y) in enumerate(((0.25, 0.5), (0.5, 0.5), (1.0, 0.5))):
        c[row, node(x, y)] = 1.0
    c[3] = np.asarray(mass @ np.ones(n)).ravel()  # the mean: int T over the unit plate
    return DescriptorSystem(
        E=e,
        A=a,
        B=b,
        C=c,
        Bw=bw,
        input_names=["T_heater"],
        output_names=["T_quarter", "T_centre", "T_edge", "T_mean"],
        disturbance_names=["q_top"],
    )
