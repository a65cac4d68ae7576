"""Mesh convergence of the 3-D wing's linear aerodynamics against finite-wing theory (issue 14).

Per mesh level, in its own process (so that its peak memory is its own): the steady
solution at zero incidence, the exact linearisation, and from it the lift slope, the
aerodynamic centre, the span loading and its span efficiency
(:func:`offline.cfd3d.verify.wing_characteristics`);
then the Richardson estimate of the lift slope over the last three levels
(:func:`offline.theory.vortex_lattice.richardson`) and every level against the thin-wing
vortex lattice (16 x 64 panels, Prandtl-Glauert) of the same planform.  Prints a Markdown
table and writes ``out/bench_cfd3d_convergence.json``::

    .venv/bin/python -m bench.cfd3d_convergence                 # levels 0 1 2 (level 2: ~1 h)
    .venv/bin/python -m bench.cfd3d_convergence --levels 0 1    # minutes
    .venv/bin/python -m bench.cfd3d_convergence --farfield 40   # another far field

``--farfield-study M [M ...]``: the far field's cost instead, on the first of
``--levels`` (level 1 unless given): the same mesh extended by ``M`` outer cells
(``Mesh3DSpec.outer_cells``: rings and stations outside the far field, every node near
the wing where it was), the lift slope against the far-field radius ``R``, the base
radius's cost in lift (the change to the largest ``R``, its first-order continuation
to ``1/R -> 0``, and the limit of :func:`offline.theory.vortex_lattice.richardson_spacings`
in ``1/R`` over the last three where they fit one order); writes
``out/bench_cfd3d_farfield.json``::

    .venv/bin/python -m bench.cfd3d_convergence --farfield-study 0 1 2 --levels 1  # ~4 min
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.common import write_result

MACH = 30.48 / 340.294  # the glideslope speed at sea level (offline.uav.FlightCondition)
#: the far-field study's steady tolerance: the roundoff floor of the relative residual
#: rises with the domain (level 0 with 2 outer cells stalls at 3.4e-10); the lift slope
#: at 1e-9 and at 1e-10 differs by 8e-11 relative on level 0 and 1.1e-10 on level 1
#: (2026-12-24, docs/benchmarks/cfd3d_farfield.json against cfd3d_convergence.json)
FARFIELD_REL_TOL = 1e-9


def one_level(
    level: int, farfield_mac: float, outer_cells: int = 0, rel_tol: float = 1e-10
) -> dict:
    """Characteristics of one level (runs in the child process)."""
    from offline.cfd.build import peak_rss_mb
    from offline.cfd.steady import SteadyOptions, SteadySolver
    from offline.cfd3d.mesh import Mesh3DSpec, build_mesh3d
    from offline.cfd3d.verify import wing_characteristics
    from offline.wing3d.vehicle import FlyingWing, equivalent_planform
    from rompc_core.euler.derivatives3d import nondimensional_derivatives_3d
    from rompc_core.euler.residual import FlowCondition
    from rompc_core.euler.residual3d import EulerResidual3D
    from rompc_core.sparse_lu import OrderedLU

    wing = FlyingWing()
    plan = equivalent_planform(wing)
    t0 = time.perf_counter()
    spec = Mesh3DSpec(level=level, farfield_mac=farfield_mac, outer_cells=outer_cells)
    mesh = build_mesh3d(spec, wing)
    problem = EulerResidual3D(mesh, FlowCondition(MACH, 0.0), np.array([wing.x_cg, wing.z_cg]))
    # 1e-10: the finer levels' roundoff floor sits near the default 1e-11 (level 2 reached
    # 1.7e-11 after 8 Newton steps and stalled there); the lift slope has long converged
    solver = SteadySolver(SteadyOptions(rel_tol=rel_tol))
    steady = solver.solve(problem)
    t_steady = time.perf_counter() - t0
    d = nondimensional_derivatives_3d(problem, steady.w)
    lu = solver.lu if solver.lu is not None else OrderedLU(d.dF_dw, problem.fill_order())
    if solver.lu is not None:  # the last Newton matrix: refine it to the Jacobian's solve
        lu = _refined(d.dF_dw, lu)
    c = wing_characteristics(problem, steady.w, d, plan, lu)
    q_s = 0.5 * MACH**2 * plan.area / problem.length**2
    return {
        "level": level,
        "farfield_mac": farfield_mac,
        "outer_cells": outer_cells,
        "steady_rel_tol": rel_tol,
        "farfield_radius_mac": mesh.farfield_radius / mesh.wing.mac,
        "farfield_plane_mac": (mesh.y_stations[-1] - mesh.wing.semispan) / mesh.wing.mac,
        "n_cfd": problem.n_state,
        "cl_alpha": c.cl_alpha,
        "x_ac_m": c.x_ac,
        "x_ac_mac": c.x_ac_mac,
        "static_margin": c.static_margin,
        "cd_alpha0": float(problem.loads(steady.w)[0] / q_s),
        "eta": c.eta.tolist(),
        "span_loading": c.span_loading.tolist(),
        "span_efficiency": c.span_efficiency,
        "induced_drag_factor": c.induced_drag_factor,
        "newton_factorisations": solver.factorisations,
        "steady_seconds": t_steady,
        "seconds": time.perf_counter() - t0,
        "peak_rss_mb": peak_rss_mb(),
    }


def _refined(jac, lu):
    """A solver of ``jac`` from a nearby factorisation: GMRES preconditioned by it."""
    import scipy.sparse.linalg as spla

    class Refined:
        def solve(self, rhs: np.ndarray) -> np.ndarray:
            pre = spla.LinearOperator(jac.shape, matvec=lu.solve)
            x, info = spla.gmres(jac, rhs, M=pre, rtol=1e-12, restart=40, maxiter=10)
            if info != 0:
                raise RuntimeError(f"refined solve did not converge (gmres info {info})")
            return x

    return Refined()


def _child(level: int, farfield_mac: float, outer_cells: int, rel_tol: float = 1e-10) -> dict:
    """:func:`one_level` in a child process (its own peak memory)."""
    cmd = [sys.executable, "-m", "bench.cfd3d_convergence", "--one", str(level)]
    cmd += ["--farfield", str(farfield_mac), "--outer-cells", str(outer_cells)]
    cmd += ["--rel-tol", str(rel_tol)]
    done = subprocess.run(cmd, check=False, capture_output=True, text=True)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"level {level}, {outer_cells} outer cells: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def farfield_study(
    level: int, farfield_mac: float, outer: list[int], out: str, argv: list[str] | None
) -> int:
    """Lift slope, static margin and ``e`` against the far-field radius (module doc)."""
    from offline.theory.vortex_lattice import richardson_spacings

    rows = []
    print("| outer cells | R (MAC) | plane (MAC) | n_CFD | CL_alpha | static margin | e | s |")
    print("|---|---|---|---|---|---|---|---|")
    failed = []
    for m in outer:
        try:
            row = _child(level, farfield_mac, m, FARFIELD_REL_TOL)
        except RuntimeError as exc:  # e.g. a steady solve at its roundoff floor
            print(f"| {m} | failed: {exc} |", flush=True)
            failed.append({"outer_cells": m, "error": str(exc)})
            continue
        rows.append(row)
        print(
            f"| {m} | {row['farfield_radius_mac']:.1f} | {row['farfield_plane_mac']:.1f} | "
            f"{row['n_cfd']:,} | {row['cl_alpha']:.4f} | {row['static_margin']:+.4f} | "
            f"{row['span_efficiency']:.4f} | {row['seconds']:.0f} |",
            flush=True,
        )
    # the base radius's cost in lift: the change to the largest radius, that change's
    # first-order continuation 1/R -> 0 (an error that decays at least as 1/R, as a 3-D
    # lifting flow's does), and the Richardson limit in 1/R where the last three fit one
    limit = None
    if len(rows) >= 2:
        cla = np.array([r["cl_alpha"] for r in rows])
        h = 1.0 / np.array([r["farfield_radius_mac"] for r in rows])
        first_order = cla[-1] - (cla[0] - cla[-1]) * h[-1] / (h[0] - h[-1])
        limit = {
            "base_rel_change_to_largest_R": float(abs(cla[0] - cla[-1]) / abs(cla[-1])),
            "cl_alpha_first_order_limit": float(first_order),
            "base_rel_err_first_order": float(abs(cla[0] - first_order) / abs(first_order)),
        }
    if len(rows) >= 3:
        try:
            est = richardson_spacings(cla, h)
            limit["cl_alpha_richardson"] = est.extrapolated
            limit["observed_order_in_1_over_R"] = est.order
            limit["base_rel_err_richardson"] = abs(cla[0] - est.extrapolated) / abs(
                est.extrapolated
            )
        except ValueError as exc:
            limit["richardson_error"] = str(exc)
    path = write_result(
        Path(out),
        "bench.cfd3d_convergence",
        argv,
        result_name="cfd3d_farfield",
        mach=MACH,
        level=level,
        runs=rows,
        failed=failed,
        limit=limit,
    )
    print(f"written {path}; R -> oo: {limit}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--farfield", type=float, default=20.0, help="far field in MACs")
    parser.add_argument("--out", default="out")
    parser.add_argument(
        "--rows",
        metavar="FILE",
        help="take the levels' solves from an earlier bench_cfd3d_convergence.json (its "
        "levels at the same --farfield) and only analyse them again",
    )
    parser.add_argument(
        "--farfield-study", type=int, nargs="+", metavar="M", help="outer cells per run"
    )
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--outer-cells", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--rel-tol", type=float, default=1e-10, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one_level(args.one, args.farfield, args.outer_cells, args.rel_tol)))
        return 0
    if args.farfield_study:
        return farfield_study(args.levels[0], args.farfield, args.farfield_study, args.out, argv)
    from offline.cfd3d import panel_method
    from offline.reports.wing3d_report import PANEL_GRID
    from offline.theory.vortex_lattice import richardson, solve
    from offline.wing3d.vehicle import equivalent_planform

    ref = solve(equivalent_planform(), n_chord=16, n_span=64, mach=MACH)
    panel = panel_method.solve_wing(grid=PANEL_GRID, mach=MACH)
    rows = []
    print(
        "| level | n_CFD | CL_alpha | vs VLM | x_ac/MAC | static margin | CD(0) | loading vs VLM"
        " | loading vs panel | e | s | MB |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    stored = {}
    if args.rows:  # the per-level solves of an earlier run, analysed again
        earlier = json.loads(Path(args.rows).read_text())
        stored = {r["level"]: r for r in earlier["levels"] if r["farfield_mac"] == args.farfield}
    for level in args.levels:
        row = dict(stored[level]) if level in stored else _child(level, args.farfield, 0)
        eta, loading = np.array(row["eta"]), np.array(row["span_loading"])
        inner = eta < 0.95
        for name, theory in (("vlm", ref), ("panel", panel)):
            want = np.interp(eta, theory.eta, theory.span_loading)
            err = np.abs(loading - want) / want
            row[f"span_loading_max_rel_err_vs_{name}"] = float(err.max())
            row[f"span_loading_max_rel_err_vs_{name}_eta_below_0p95"] = float(err[inner].max())
        rows.append(row)
        print(
            f"| {level} | {row['n_cfd']:,} | {row['cl_alpha']:.4f} | "
            f"{row['cl_alpha'] / ref.cl_alpha - 1:+.2%} | {row['x_ac_mac']:.4f} | "
            f"{row['static_margin']:+.4f} | {row['cd_alpha0']:.5f} | "
            f"{row['span_loading_max_rel_err_vs_vlm_eta_below_0p95']:.3f} | "
            f"{row['span_loading_max_rel_err_vs_panel_eta_below_0p95']:.3f} | "
            f"{row['span_efficiency']:.4f} | "
            f"{row['seconds']:.0f} | {row['peak_rss_mb']:.0f} |",
            flush=True,
        )
    extrapolated = None
    if len(rows) >= 3:
        extrapolated = {}
        for key, theory in (
            ("cl_alpha", (panel.cl_alpha, ref.cl_alpha)),
            ("x_ac_m", (panel.x_ac, ref.x_ac)),
            ("span_efficiency", (panel.span_efficiency, ref.span_efficiency)),
        ):
            try:
                est = richardson([r[key] for r in rows])
                extrapolated[key] = {
                    "extrapolated": est.extrapolated,
                    "observed_order": est.order,
                    "finest_rel_err_estimate": est.relative_error,
                    "rel_err_vs_panel": est.extrapolated / theory[0] - 1.0,
                    "rel_err_vs_vlm": est.extrapolated / theory[1] - 1.0,
                }
            except ValueError as exc:
                extrapolated[key] = {"error": str(exc)}
    path = write_result(
        Path(args.out),
        __name__ if __name__ != "__main__" else "bench.cfd3d_convergence",
        argv,
        mach=MACH,
        panel={
            "grid": dataclasses.asdict(PANEL_GRID),
            "n_panels": panel.n_panels,
            "cl_alpha": panel.cl_alpha,
            "x_ac_m": panel.x_ac,
            "span_efficiency": panel.span_efficiency,
            "eta": panel.eta.tolist(),
            "span_loading": panel.span_loading.tolist(),
        },
        vlm={
            "cl_alpha": ref.cl_alpha,
            "x_ac_mac": ref.x_ac_mac,
            "x_ac_m": ref.x_ac,
            "span_efficiency": ref.span_efficiency,
            "induced_drag_factor": ref.induced_drag_factor,
        },
        levels=rows,
        rows_from=(
            {"file": args.rows, "command": earlier["command"], "date": earlier["machine"]["date"]}
            if args.rows
            else None
        ),
        richardson=extrapolated,
    )
    print(f"written {path}; Richardson: {extrapolated}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
