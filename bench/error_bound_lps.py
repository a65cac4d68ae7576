"""Benchmark of the error-bound LPs (paper IV.E) on the default model: the banded
interior point of ``offline.synthesis.banded_lp`` against HiGHS, side by side.

    .venv/bin/python -m bench.error_bound_lps             # all 8 outputs, both solvers
    .venv/bin/python -m bench.error_bound_lps --outputs 0 5 --highs-outputs 0

Builds the LPs exactly as the controller stage does (cached CFD model and ROM, fluid
kernel, closed-loop impulse responses; tau = 1000 MPC steps, so 28,000 variables and
25,974 equality rows each), then solves each output's LP with every solver in turn.
Reported per LP: seconds, iterations and the rigorous (weak-duality) bound, and
``(banded - HiGHS) / HiGHS``: both are valid upper bounds, so the smaller is the better;
the banded one must not be looser by more than 1e-6 relative.  Writes ``out/bench_lps.json`` and the
``error_bound_lp_seconds`` / ``error_bound_lp_peers`` keys of ``out/bench.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from bench.common import machine, merge_bench_json
from offline.aero_model import model_from_cfd
from offline.cfd.build import build_cfd_model
from offline.config import cfd_config_from_dict, load_config, synthesis_config_from_dict
from offline.synthesis.rom_stage import build_rom_stage
from offline.synthesis.tightening import (
    OUTPUT_NAMES,
    KernelStepper,
    RPartLP,
    closed_loop_responses,
    r_part_box,
)
from rompc_core.fluid_kernel import fluid_kernel

AGREE_REL = 1e-6


def build_lps(cache: Path) -> tuple[dict, np.ndarray]:
    """``(ad, bd, r_box)`` and the coefficients (8, tau, n + m) of the default model."""
    data = load_config(None)
    build = build_cfd_model(cfd_config_from_dict(data), cache_dir=cache)
    syn = synthesis_config_from_dict(data)
    model = model_from_cfd(build)
    stage = build_rom_stage(model, syn, cache)
    cs, cons = syn.control, syn.constraints
    kernel = fluid_kernel(stage.fom, cs.substep, model.fluid_order, max_lags=cs.substeps * cs.tau)
    rom, g = stage.rom, stage.gains
    resp = closed_loop_responses(
        KernelStepper(kernel), rom.Ar, rom.Br, rom.Cr, g.K, g.L, cs.substep, cs.substeps, cs.tau
    )
    _, r_box = r_part_box(g.Ad, g.Bd, cons.state_burn_in, cons.input)
    coeffs = np.stack(
        [np.ascontiguousarray(resp.c_r[0, ::-1, o, :]) for o in range(len(OUTPUT_NAMES))]
    )
    return {"ad": g.Ad, "bd": g.Bd, "r_box": r_box}, coeffs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--outputs", type=int, nargs="+", default=list(range(8)))
    parser.add_argument(
        "--highs-outputs", type=int, nargs="*", default=None, help="default: all --outputs"
    )
    parser.add_argument("--cache", default=".cache/offline")
    parser.add_argument("--out", default="out/bench_lps.json")
    parser.add_argument("--bench-json", default="out/bench.json")
    args = parser.parse_args(argv)
    highs_outputs = args.outputs if args.highs_outputs is None else args.highs_outputs
    bad = sorted({o for o in args.outputs + highs_outputs if not 0 <= o < len(OUTPUT_NAMES)})
    if bad:
        parser.error(f"--outputs must be in 0..{len(OUTPUT_NAMES) - 1}, got {bad}")
    load_start = machine()["load_average"]
    t0 = time.perf_counter()
    sys_args, coeffs = build_lps(Path(args.cache))
    setup = time.perf_counter() - t0
    window = coeffs.shape[1]
    rows = []
    for o in args.outputs:
        row = {"output": OUTPUT_NAMES[o]}
        for solver in ("banded", "ipm"):
            if solver == "ipm" and o not in highs_outputs:
                continue
            t = time.perf_counter()
            lp = RPartLP(sys_args["ad"], sys_args["bd"], sys_args["r_box"], window, solver=solver)
            bound, _, _ = lp.maximise(coeffs[o])
            row[solver] = {
                "seconds": time.perf_counter() - t,
                "bound": bound,
                "iterations": lp.last_info.get("iterations"),
            }
        if "ipm" in row:
            # both are valid upper bounds; the banded one must not be the looser
            rel = (row["banded"]["bound"] - row["ipm"]["bound"]) / abs(row["ipm"]["bound"])
            row["rel_difference"] = rel
            if rel > AGREE_REL:
                print(
                    f"banded bound looser than HiGHS's for {row['output']}: {rel:.2e}",
                    file=sys.stderr,
                )
                return 1
        rows.append(row)
        print(json.dumps(row), flush=True)
    banded = [r["banded"]["seconds"] for r in rows]
    highs = [r["ipm"]["seconds"] for r in rows if "ipm" in r]
    result = {
        "window": window,
        "variables": int(coeffs[0].size),
        "setup_seconds": setup,
        "lps": rows,
        "banded_seconds": {"median": float(np.median(banded)), "max": float(np.max(banded))},
        "highs_ipm_seconds": (
            {"median": float(np.median(highs)), "max": float(np.max(highs))} if highs else None
        ),
        "machine": machine(),
        "load_start": load_start,
        "command": "python -m bench.error_bound_lps "
        + " ".join(sys.argv[1:] if argv is None else argv),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    keys = {"error_bound_lp_seconds": result["banded_seconds"]}
    if highs:
        keys["error_bound_lp_peers"] = {"HiGHS interior point": result["highs_ipm_seconds"]}
    merge_bench_json(args.bench_json, keys)
    print("| output | banded s (iter) | HiGHS ipm s | banded bound | (banded - HiGHS) / HiGHS |")
    print("|---|---|---|---|---|")
    for r in rows:
        h = r.get("ipm")
        print(
            f"| {r['output']} | {r['banded']['seconds']:.2f} ({r['banded']['iterations']}) | "
            f"{h['seconds']:.2f} | {r['banded']['bound']:.6g} | {r['rel_difference']:+.1e} |"
            if h
            else f"| {r['output']} | {r['banded']['seconds']:.2f} ({r['banded']['iterations']}) "
            f"| – | {r['banded']['bound']:.6g} | – |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
