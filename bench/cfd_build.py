"""Benchmark of the CFD stage per mesh level, for either CFD model.

Each level runs in its own process, without the cache, so that its peak resident
memory is its own. Prints a Markdown table and writes ``out/bench_cfd.json`` (the
2-D section) or ``out/bench_cfd_wing3d.json`` (the 3-D wing), with the machine and
date::

    .venv/bin/python -m bench.cfd_build                     # the section, levels 1-4
    .venv/bin/python -m bench.cfd_build --levels 1 2        # a subset
    .venv/bin/python -m bench.cfd_build --model wing3d      # the wing, levels 0-4
    .venv/bin/python -m bench.cfd_build --model wing3d --levels 2 --through build

The section's row is the whole build: mesh + steady solve + trim + linearisation.
The wing's levels climb a ladder of stages as far as ``--through`` says (default:
:data:`WING_THROUGH`): ``mesh`` (generation and cell geometry), ``residual`` (one
evaluation at the free stream), ``jacobian`` (the exact state Jacobian by coloured
complex steps, the matrix every Newton step and the linearisation factorise), and
``build`` (steady solve, glideslope trim and linearisation, as the main job builds
it). The finer levels stop below ``build`` because the direct solver does not reach
them on this machine (docs/cfd.md section 20.5): their rows say what the pieces that
do run cost, for the large-model work.

Targets (issue: CFD model): the section's default level (2) in 120 s or less, peak RSS
under 4 GB; the wing's default level (1) built in 60 s or less (issue 14).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

from bench.common import machine

TARGET_SECONDS = 120.0
TARGET_RSS_MB = 4096.0
WING_TARGET_SECONDS = 60.0
WING_STAGES = ("mesh", "residual", "jacobian", "build")
#: how far each of the wing's levels goes by default: the direct solver's build on
#: levels 0-1 (level 2 took 2,041 s and 8.9 GB for one steady solve in
#: bench.cfd3d_convergence), the Jacobian on 2-4
WING_THROUGH = {0: "build", 1: "build", 2: "jacobian", 3: "jacobian", 4: "jacobian"}


def one_level(level: int) -> dict:
    """Build the section's model of ``level`` without cache; return timings (in the child)."""
    from offline.cfd.build import CFDConfig, build_cfd_model, peak_rss_mb
    from offline.cfd.mesh import MeshSpec

    t0 = time.perf_counter()
    build = build_cfd_model(CFDConfig(mesh=MeshSpec(level=level)), cache_dir=None)
    seconds = time.perf_counter() - t0
    meta = build.model.meta
    return {
        "level": level,
        "n_cfd": build.model.n_cfd,
        "seconds": seconds,
        "stage_seconds": build.stage_seconds,
        "peak_rss_mb": peak_rss_mb(),
        "alpha0_deg": float(meta["alpha0_rad"]) * 57.29577951308232,
        "thrust0_N": meta["thrust0_N"],
        "steady_rel_residual": meta["steady_rel_residual"],
        "h0_nnz": int(build.model.H0.nnz),
    }


def one_wing_level(level: int, through: str) -> dict:
    """The wing's stages on ``level`` up to ``through`` (in the child): seconds of each,
    the Jacobian's nonzeros, the build's trim, and the process's peak RSS."""
    import numpy as np

    from offline.cfd.build import peak_rss_mb
    from offline.cfd3d.build import Wing3DConfig, build_wing3d_model
    from offline.cfd3d.mesh import Mesh3DSpec, build_mesh3d
    from rompc_core.euler.residual3d import EulerResidual3D, FlowCondition

    config = Wing3DConfig(mesh=Mesh3DSpec(level=level))
    stages = WING_STAGES[: WING_STAGES.index(through) + 1]
    row: dict = {"level": level, "through": through, "seconds": {}}
    t0 = time.perf_counter()
    mesh = build_mesh3d(config.mesh, config.vehicle)
    geometry = mesh.geometry()
    row["seconds"]["mesh"] = time.perf_counter() - t0
    row["cells"] = int(mesh.n_cells)
    row["n_cfd"] = int(mesh.n_cfd)
    problem = EulerResidual3D(
        mesh=geometry,
        flow=FlowCondition(mach=config.flight.mach, alpha=0.0),
        centre=np.array([config.vehicle.x_cg, config.vehicle.z_cg]),
        options=config.flux,
        length=config.vehicle.mac,
    )
    w = problem.freestream_state()
    if "residual" in stages:
        t0 = time.perf_counter()
        problem.residual(w)
        row["seconds"]["residual"] = time.perf_counter() - t0
    if "jacobian" in stages:
        t0 = time.perf_counter()
        jac = problem.state_jacobian(w)
        row["seconds"]["jacobian"] = time.perf_counter() - t0
        row["jacobian_nnz"] = int(jac.nnz)
        del jac
    if "build" in stages:
        t0 = time.perf_counter()
        build = build_wing3d_model(config, cache_dir=None)
        row["seconds"]["build"] = time.perf_counter() - t0
        row["build_stage_seconds"] = build.stage_seconds
        meta = build.model.meta
        row["alpha0_deg"] = float(np.degrees(meta["alpha0_rad"]))
        row["thrust0_N"] = float(meta["thrust0_N"])
        row["steady_rel_residual"] = float(meta["steady_rel_residual"])
    row["peak_rss_mb"] = peak_rss_mb()
    return row


def _child(args: list[str]) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "bench.cfd_build", *args],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        raise SystemExit(proc.returncode)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _section(levels: list[int], out: Path) -> None:
    rows = []
    for level in levels:
        rows.append(_child(["--one", str(level)]))
        r = rows[-1]
        print(
            f"level {level}: n_cfd {r['n_cfd']:,}  {r['seconds']:.1f} s  {r['peak_rss_mb']:.0f} MB",
            flush=True,
        )
    print()
    print("| level | n_CFD | mesh + steady + trim + linearise (s) | peak RSS (MB) |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['level']} | {r['n_cfd']:,} | {r['seconds']:.1f} | {r['peak_rss_mb']:.0f} |")
    default = next((r for r in rows if r["level"] == 2), None)
    result = {
        "machine": machine(),
        "model": "section2d",
        "levels": rows,
        "target_seconds_default_level": TARGET_SECONDS,
        "target_peak_rss_mb_default_level": TARGET_RSS_MB,
    }
    if default:
        result["default_level_meets_targets"] = (
            default["seconds"] <= TARGET_SECONDS and default["peak_rss_mb"] <= TARGET_RSS_MB
        )
    _write(out, result)


def _wing(levels: list[int], through: str | None, out: Path, argv: list[str]) -> None:
    rows = []
    for level in levels:
        stage = through or WING_THROUGH[level]
        rows.append(_child(["--one-wing", str(level), "--through", stage]))
        r = rows[-1]
        times = ", ".join(f"{k} {v:.2f} s" for k, v in r["seconds"].items())
        print(
            f"level {level}: n_cfd {r['n_cfd']:,}  {times}  {r['peak_rss_mb']:.0f} MB", flush=True
        )
    print()
    print(
        "| level | cells | n_CFD | mesh s | residual s | Jacobian s | Jacobian nonzeros "
        "| build s (steady + trim + linearise) | peak RSS (MB) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        s = r["seconds"]
        cell = partial(_cell, s)
        nnz = f"{r['jacobian_nnz']:,}" if "jacobian_nnz" in r else "not run"
        print(
            f"| {r['level']} | {r['cells']:,} | {r['n_cfd']:,} | {cell('mesh')} | "
            f"{cell('residual')} | {cell('jacobian', '{:.1f}')} | {nnz} | "
            f"{cell('build', '{:.1f}')} | {r['peak_rss_mb']:.0f} |"
        )
    default = next((r for r in rows if r["level"] == 1 and "build" in r["seconds"]), None)
    result = {
        "machine": machine(),
        "command": "python -m bench.cfd_build " + " ".join(argv),
        "model": "wing3d",
        "levels": rows,
        "target_build_seconds_default_level": WING_TARGET_SECONDS,
    }
    if default:
        result["default_level_meets_target"] = default["seconds"]["build"] <= WING_TARGET_SECONDS
    _write(out, result)


def _cell(seconds: dict, key: str, fmt: str = "{:.2f}") -> str:
    return fmt.format(seconds[key]) if key in seconds else "not run"


def _write(out: Path, result: dict) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(out)
    print(f"\nwrote {out}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=("section2d", "wing3d"), default="section2d")
    parser.add_argument("--levels", type=int, nargs="+", help="default: section 1-4, wing 0-4")
    parser.add_argument(
        "--through",
        choices=WING_STAGES,
        help="the wing: the last stage run on every level (default: WING_THROUGH)",
    )
    parser.add_argument("--out", help="default: out/bench_cfd.json, out/bench_cfd_wing3d.json")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--one-wing", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one_level(args.one)))
        return 0
    if args.one_wing is not None:
        print(json.dumps(one_wing_level(args.one_wing, args.through)))
        return 0
    if args.model == "section2d":
        if args.through is not None:
            parser.error("--through is for --model wing3d (the section's row is the build)")
        _section(args.levels or [1, 2, 3, 4], Path(args.out or "out/bench_cfd.json"))
        return 0
    from offline.cfd3d.mesh import MAX_LEVEL

    levels = args.levels or list(range(MAX_LEVEL + 1))
    bad = [lv for lv in levels if not 0 <= lv <= MAX_LEVEL]
    if bad:
        parser.error(f"--levels: the wing's levels are 0 to {MAX_LEVEL}, got {bad}")
    _wing(levels, args.through, Path(args.out or "out/bench_cfd_wing3d.json"), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
