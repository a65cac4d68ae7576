"""Verification report of the CFD stage: checks, mesh convergence, figures (paper Fig. 10)."""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from offline.cfd.build import CFDBuild, peak_rss_mb
from offline.cfd.mesh import build_mesh, prolong
from offline.cfd.steady import SteadySolver, sequenced_solve
from offline.cfd.trim import make_problem
from offline.cfd.verify import (
    fluid_eigenvalues,
    freestream_residual,
    jacobian_errors,
    lift_slope,
    lift_slope_theory,
    linear_vs_nonlinear,
)
from rompc_core.euler.derivatives import nondimensional_derivatives
from rompc_core.euler.gas import primitive
from rompc_core.euler.jacobian import colour_cells
from rompc_core.euler.residual import EulerResidual
from rompc_core.sparse_lu import OrderedLU, grid_permutation

log = logging.getLogger(__name__)


def mesh_convergence(build: CFDBuild, levels: tuple[int, ...]) -> list[dict]:
    """Lift slope, spurious drag and pitching moment at the trim angle on each level."""
    cfg = build.config
    alpha0 = float(build.model.meta["alpha0_rad"])
    rows = []
    previous: tuple[int, np.ndarray] | None = None
    for level in sorted(levels):
        t0 = time.perf_counter()
        spec = dataclasses.replace(cfg.mesh, level=level)
        mesh = build.mesh if level == cfg.mesh.level else build_mesh(spec)
        problem = make_problem(mesh, cfg.uav, cfg.flight, alpha0, cfg.flux)
        solver = SteadySolver(cfg.steady)
        if level == cfg.mesh.level:
            w = build.trim_state()
        elif previous is not None and previous[0] == level - 1:
            w = solver.solve(problem, w0=prolong(previous[1])).w
        else:
            w = sequenced_solve(
                lambda m: make_problem(m, cfg.uav, cfg.flight, alpha0, cfg.flux), mesh, solver
            ).w
        previous = (level, w)
        d = nondimensional_derivatives(problem, w, colour_cells(mesh.ni, mesh.nj))
        slope = lift_slope(problem, d)
        loads = problem.loads(w)
        q = 0.5 * cfg.flight.mach**2
        ca, sa = np.cos(alpha0), np.sin(alpha0)
        rows.append(
            {
                "level": level,
                "n_cfd": mesh.n_cfd,
                "lift_slope_per_rad": slope,
                "cl": float((loads[1] * ca - loads[0] * sa) / q),
                "cd_spurious": float((loads[0] * ca + loads[1] * sa) / q),
                "cm_cg": float(loads[2] / q),
                "seconds": time.perf_counter() - t0,
            }
        )
        log.info(
            "mesh convergence: level %d  CL_alpha %.4f /rad  (%.1f s)",
            level,
            slope,
            rows[-1]["seconds"],
        )
    return rows


def plot_pressure(problem: EulerResidual, w: np.ndarray, out_dir: Path) -> list[Path]:
    """Cp field around the section and surface Cp curve at trim (cf. paper Fig. 10)."""
    mesh = problem.mesh
    q = primitive(w, problem.gamma)
    cp = (q[3] - problem.q_inf[3]) / (0.5 * problem.flow.mach**2)
    nodes = np.concatenate([mesh.nodes, mesh.nodes[:1]], axis=0)
    cp_wrapped = np.concatenate([cp, cp[:1]], axis=0)[:-1]

    fig, ax = plt.subplots(figsize=(9, 4.8))
    pc = ax.pcolormesh(
        nodes[..., 0], nodes[..., 1], cp_wrapped, cmap="RdBu_r", vmin=-1.0, vmax=1.0, shading="flat"
    )
    ax.fill(mesh.wall_nodes[:, 0], mesh.wall_nodes[:, 1], color="0.3")
    ax.set_xlim(-0.6, 1.6)
    ax.set_ylim(-0.6, 0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("x / c (aft)")
    ax.set_ylabel("z / c (up)")
    ax.set_title(
        f"Pressure coefficient at trim, M = {problem.flow.mach:.3f}, "
        f"alpha0 = {np.degrees(problem.flow.alpha):.2f} deg"
    )
    fig.colorbar(pc, ax=ax, label="Cp")
    fig.tight_layout()
    field_png = out_dir / "cfd_cp_field.png"
    fig.savefig(field_png, dpi=130)
    plt.close(fig)

    x, cps = problem.wall_pressure_coefficient(w)
    z = mesh.jface_mid[1, :, 0]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    upper = z >= 0
    for mask, label in ((upper, "upper surface"), (~upper, "lower surface")):
        order = np.argsort(x[mask])
        ax.plot(x[mask][order], cps[mask][order], "o-", ms=3, label=label)
    ax.invert_yaxis()
    ax.set_xlabel("x / c")
    ax.set_ylabel("Cp")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("Surface pressure coefficient at trim")
    fig.tight_layout()
    curve_png = out_dir / "cfd_cp_surface.png"
    fig.savefig(curve_png, dpi=130)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for j in range(mesh.nj + 1):
        ax.plot(nodes[:, j, 0], nodes[:, j, 1], "k-", lw=0.3)
    for i in range(mesh.ni):
        ax.plot(mesh.nodes[i, :, 0], mesh.nodes[i, :, 1], "k-", lw=0.3)
    ax.set_xlim(-0.5, 1.5)
    ax.set_ylim(-0.5, 0.5)
    ax.set_aspect("equal")
    ax.set_title(
        f"O-grid near the section, level {mesh.spec.level} "
        f"({mesh.ni} x {mesh.nj} cells, far field {mesh.spec.farfield_chords:g} c)"
    )
    fig.tight_layout()
    mesh_png = out_dir / "cfd_mesh.png"
    fig.savefig(mesh_png, dpi=130)
    plt.close(fig)
    return [field_png, curve_png, mesh_png]


def cfd_report(
    build: CFDBuild, out_dir: Path, seed: int = 0, convergence_levels: tuple[int, ...] = (1, 2, 3)
) -> tuple[dict, str]:
    """Run every CFD check; return the ``cfd`` section of report.json and Markdown."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = build.config
    model = build.model
    meta = model.meta
    problem = build.problem()
    w0 = build.trim_state()

    moving = np.array([0.3, -0.2, np.radians(4.0)])
    rates = np.array([0.02, -0.01, 0.05])
    ff_problem = EulerResidual(
        problem.mesh, problem.flow, problem.centre, problem.options, wall="farfield"
    )
    fs_res = freestream_residual(ff_problem, moving, rates)

    d = nondimensional_derivatives(problem, w0, colour_cells(problem.mesh.ni, problem.mesh.nj))
    jac = jacobian_errors(problem, w0, d, rng)
    order = grid_permutation(problem.mesh.ni, problem.mesh.nj)
    lu = OrderedLU(d.dF_dw, order)
    lvn = linear_vs_nonlinear(problem, w0, d, lu=lu, options=cfg.steady)
    slope = lift_slope(problem, d, lu)
    theory = lift_slope_theory(cfg.flight.mach, cfg.mesh.thickness)
    eigs = fluid_eigenvalues(model, order=order)
    conv = mesh_convergence(build, convergence_levels)
    figures = plot_pressure(problem, w0, out_dir)

    seconds_build = sum(build.stage_seconds.values())
    section = {
        "n_cfd": model.n_cfd,
        "mesh_level": int(meta["mesh_level"]),
        "mach": float(meta["mach"]),
        "alpha0_deg": float(np.degrees(meta["alpha0_rad"])),
        "theta0_deg": float(np.degrees(meta["theta0_rad"])),
        "thrust0_N": float(meta["thrust0_N"]),
        "moment0_Nm": float(meta["moment0_Nm"]),
        "lift_slope_per_rad": slope,
        "lift_slope_theory_per_rad": theory,
        "lift_slope_rel_err": abs(slope - theory) / theory,
        "freestream_residual": fs_res,
        "jacobian_rel_err": jac["max"],
        "jacobian_rel_err_by_block": {k: v for k, v in jac.items() if k != "max"},
        "linear_vs_nonlinear_rel_err": lvn.force_rel_err,
        "linear_vs_nonlinear_moment_rel_err": lvn.moment_rel_err,
        "fluid_rightmost_eig_real": float(eigs[0].real),
        "fluid_rightmost_eigs": [[float(e.real), float(e.imag)] for e in eigs[:6]],
        "steady_rel_residual": float(meta["steady_rel_residual"]),
        "mesh_convergence": conv,
        "build_cached": build.cached,
        "build_seconds": seconds_build,
        "stage_seconds": meta.get("stage_seconds", build.stage_seconds),
        "seconds": seconds_build + time.perf_counter() - t0,
        "peak_rss_mb": peak_rss_mb(),
        "figures": [p.name for p in figures],
    }
    return section, cfd_markdown(section)


def cfd_markdown(s: dict) -> str:
    lines = [
        "## CFD aerodynamic model",
        "",
        (
            f"NACA 0012 section, O-grid level {s['mesh_level']} (n_CFD = {s['n_cfd']:,}), "
            f"Mach {s['mach']:.4f}."
        ),
        "",
        "| trim | value |",
        "|---|---|",
        f"| alpha0 | {s['alpha0_deg']:.4f} deg |",
        f"| theta0 | {s['theta0_deg']:.4f} deg |",
        f"| T_c0 | {s['thrust0_N']:.3f} N |",
        f"| M_c0 | {s['moment0_Nm']:.4f} N m |",
        f"| steady relative residual | {s['steady_rel_residual']:.2e} |",
        "",
        "| check | measured | requirement |",
        "|---|---|---|",
        (
            f"| free-stream preservation on a moving mesh | {s['freestream_residual']:.2e} "
            "| <= 1e-12 |"
        ),
        (
            f"| Jacobians vs central differences (worst block) | {s['jacobian_rel_err']:.2e} "
            "| <= 1e-6 |"
        ),
        (
            f"| linear vs nonlinear force change, dtheta = 0.1 deg | "
            f"{100 * s['linear_vs_nonlinear_rel_err']:.3f} % | <= 1 % |"
        ),
        f"| ... moment change | {100 * s['linear_vs_nonlinear_moment_rel_err']:.3f} % | |",
        (
            f"| lift slope vs theory ({s['lift_slope_theory_per_rad']:.4f} /rad) | "
            f"{s['lift_slope_per_rad']:.4f} /rad ({100 * s['lift_slope_rel_err']:.2f} %) | <= 5 % |"
        ),
        (
            f"| rightmost eigenvalue of -A0^-1 H0 (real part) | "
            f"{s['fluid_rightmost_eig_real']:.4g} 1/s | < 0 |"
        ),
        "",
        (
            "Rightmost fluid eigenvalues (1/s, shift-invert at 0, 30i, 100i, 300i): "
            + ", ".join(f"{re:.3f}{im:+.3f}i" for re, im in s["fluid_rightmost_eigs"])
        ),
        "",
        "Mesh convergence at the trim angle of attack:",
        "",
        "| level | n_CFD | CL_alpha (1/rad) | CL | CD (spurious) | Cm about c.g. | seconds |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in s["mesh_convergence"]:
        lines.append(
            f"| {r['level']} | {r['n_cfd']:,} | {r['lift_slope_per_rad']:.4f} | {r['cl']:.5f} "
            f"| {r['cd_spurious']:.2e} | {r['cm_cg']:.5f} | {r['seconds']:.1f} |"
        )
    lines += [
        "",
        (
            f"Build {s['build_seconds']:.1f} s (cached: {s['build_cached']}), whole stage "
            f"{s['seconds']:.1f} s, peak RSS {s['peak_rss_mb']:.0f} MB."
        ),
        "",
        "![Cp field](cfd_cp_field.png)",
        "",
        "![surface Cp](cfd_cp_surface.png)",
        "",
    ]
    return "\n".join(lines)
