"""Figures of the 3-D wing's CFD model, after the paper's (issue 14, item 6).

* ``wing3d_mesh.png``: the surface mesh of the whole aircraft, the half span mirrored
  about the symmetry plane, in plan and in perspective (cf. paper Fig. 5);
* ``wing3d_cp.png``: the wall pressure coefficient at trim on the upper and lower
  surfaces in plan, and chordwise ``Cp`` at three span stations (cf. paper Fig. 10);
* ``wing3d_span_loading.png``: the span loading ``c c_l / (C_L c_avg)`` of the lift
  slope, Euler against the thick-wing panel method, the thin vortex lattice and the
  elliptic loading (docs/cfd.md section 20.5).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offline.cfd3d.mesh import Mesh3D
from rompc_core.euler.residual3d import EulerResidual3D

#: stations (2 y / b) of the chordwise Cp curves
CP_STATIONS = (0.2, 0.5, 0.8)


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_surface_mesh(mesh: Mesh3D, out_dir: Path) -> Path:
    """The wall nodes of wing and tip cap, both halves (plan view and perspective)."""
    wall = mesh.nodes[:, :, 0, : mesh.k_tip + 1]  # (3, ni, kt + 1)
    ring = np.concatenate([wall, wall[:, :1]], axis=1)  # close the section
    fig = plt.figure(figsize=(13, 5.5))
    plan = fig.add_subplot(1, 2, 1)
    persp = fig.add_subplot(1, 2, 2, projection="3d", computed_zorder=False)
    upper = ring[:, : mesh.shape[0] // 2 + 1]
    for side in (1.0, -1.0):
        x, y = upper[0], side * upper[1]
        plan.plot(y, x, "k-", lw=0.3)
        plan.plot(y.T, x.T, "k-", lw=0.3)
        xr, yr, zr = ring[0], side * ring[1], ring[2]
        persp.plot_wireframe(yr, xr, zr, color="k", lw=0.25, rstride=1, cstride=1)
    plan.invert_yaxis()
    plan.set_aspect("equal")
    plan.set_xlabel("y (m, starboard)")
    plan.set_ylabel("x (m, aft of the apex)")
    plan.set_title("Upper surface, plan view")
    persp.set_xlabel("y (m)")
    persp.set_ylabel("x (m)")
    persp.set_zticks([])
    persp.set_box_aspect((np.ptp(ring[1]) * 2, np.ptp(ring[0]), 3 * np.ptp(ring[2])), zoom=1.3)
    persp.invert_yaxis()
    persp.view_init(elev=30, azim=-50)
    persp.set_title("Perspective from ahead and above (z scaled x 3)")
    ni, nj, nk = mesh.shape
    fig.suptitle(
        f"Surface mesh, level {mesh.spec.level}: {ni} cells around x {mesh.k_tip} spanwise "
        f"on the half wall ({ni} x {nj} x {nk} cells, n_CFD = {mesh.n_cfd:,})"
    )
    return _save(fig, out_dir / "wing3d_mesh.png")


def plot_surface_cp(problem: EulerResidual3D, w: np.ndarray, out_dir: Path) -> Path:
    """Wall ``Cp`` at trim in plan on both surfaces, and chordwise at :data:`CP_STATIONS`."""
    centres, cp = problem.wall_pressure_coefficient(w)
    mesh = problem.mesh
    half = mesh.shape[0] // 2
    nodes = mesh.nodes[:, :, 0, : mesh.k_tip + 1]
    nodes = np.concatenate([nodes, nodes[:, :1]], axis=1)
    semispan = float(mesh.y_stations[mesh.k_tip])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    lim = float(np.percentile(np.abs(cp), 99))
    for ax, name, cells in (
        (axes[0], "upper", slice(0, half)),
        (axes[1], "lower", slice(half, None)),
    ):
        node_rows = slice(cells.start, (cells.stop or mesh.shape[0]) + 1)
        pc = ax.pcolormesh(
            nodes[1, node_rows],
            nodes[0, node_rows],
            cp[cells],
            cmap="RdBu_r",
            vmin=-lim,
            vmax=lim,
            shading="flat",
        )
        ax.invert_yaxis()
        ax.set_aspect("equal")
        ax.set_xlabel("y (m)")
        ax.set_ylabel("x (m, aft of the apex)")
        ax.set_title(f"{name} surface")
        fig.colorbar(pc, ax=ax, label="Cp")
    ax = axes[2]
    mid = 0.5 * (mesh.y_stations[1:] + mesh.y_stations[:-1])[: mesh.k_tip] / semispan
    for station, colour in zip(CP_STATIONS, ("C0", "C1", "C2"), strict=True):
        k = int(np.argmin(np.abs(mid - station)))
        x = centres[0, :, k]
        x_le, chord = x.min(), np.ptp(x)
        for cells, style in ((slice(0, half), "o-"), (slice(half, None), "s--")):
            order = np.argsort(x[cells])
            ax.plot(
                ((x[cells] - x_le) / chord)[order],
                cp[cells, k][order],
                style,
                color=colour,
                ms=2.5,
                label=f"2y/b = {mid[k]:.2f}" if style == "o-" else None,
            )
    ax.invert_yaxis()
    ax.set_xlabel("x / c (local chord)")
    ax.set_ylabel("Cp (solid upper, dashed lower)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("chordwise Cp")
    fig.suptitle(
        f"Wall pressure coefficient at trim, M = {problem.flow.mach:.4f}, "
        f"alpha0 = {np.degrees(problem.flow.alpha):.2f} deg"
    )
    return _save(fig, out_dir / "wing3d_cp.png")


def plot_span_loading(
    curves: dict[str, tuple[np.ndarray, np.ndarray]], out_dir: Path, title: str
) -> Path:
    """Span loadings ``label -> (eta, loading)`` with the elliptic loading ``4/pi sqrt(1-eta^2)``."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for (label, (eta, loading)), style in zip(curves.items(), ("o-", "-", "--", ":"), strict=False):
        ax.plot(eta, loading, style, ms=3, label=label)
    eta = np.linspace(0.0, 1.0, 201)
    ax.plot(eta, 4.0 / np.pi * np.sqrt(1.0 - eta**2), "k:", lw=1, label="elliptic")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("2 y / b")
    ax.set_ylabel("c c_l / (C_L c_avg)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return _save(fig, out_dir / "wing3d_span_loading.png")
