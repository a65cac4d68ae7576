"""Benchmark: balanced truncation of the CFD fluid subsystem (paper V.A).

The fluid part of eq. (3) as a descriptor system ``E w' = A w + B u``, ``y = C w``
with ``E = diag(A0)`` (cell areas), ``A = -H0``, ``B = -[G0 C0]`` (inputs
``[xi, xi']``), ``C = P0`` (the generalized forces); the inputs are *not* scaled
(balanced truncation is invariant under neither input nor output scaling, so a
scaling would change the reduced model).  Prints a table and writes
``out/bench_bt.json``::

    .venv/bin/python -m bench.bt_fluid                # default mesh, tail 1e-3
    .venv/bin/python -m bench.bt_fluid --grid 41      # more frequencies

Target: balanced truncation (both Gramians, SVD, projection) under 60 s on the
2-core development machine.  BLAS runs single-threaded (set before numpy is
imported): SuperLU's complex factorisations are many times slower with threaded
OpenBLAS when the other core is busy.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from offline.cfd.build import CFDConfig, build_cfd_model, peak_rss_mb
from offline.reduction import balanced_truncation, frequency_response
from rompc_core.systems import DescriptorSystem

TARGET_SECONDS = 60.0


def fluid_system(model) -> DescriptorSystem:
    """``A0 w' = -H0 w - G0 xi - C0 xi'``, output ``P0 w`` (eq. 3, 4)."""
    return DescriptorSystem(
        E=sp.diags(model.A0),
        A=-model.H0,
        B=-np.hstack([model.G0, model.C0]),
        C=model.P0,
        input_names=["px", "pz", "theta", "px_dot", "pz_dot", "theta_dot"],
        output_names=["Fx", "Fz", "My"],
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tail-tol", type=float, default=1e-3)
    parser.add_argument("--adi-tol", type=float, default=1e-10)
    parser.add_argument("--grid", type=int, default=25, help="frequencies in 1e-2..1e4 rad/s")
    parser.add_argument("--cache-dir", default=".cache/offline")
    parser.add_argument("--out", default="out/bench_bt.json")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    build = build_cfd_model(CFDConfig(), cache_dir=args.cache_dir)
    load_s = time.perf_counter() - t0
    fluid = fluid_system(build.model)

    t0 = time.perf_counter()
    res = balanced_truncation(fluid, tail_tol=args.tail_tol, adi_tol=args.adi_tol)
    bt_s = time.perf_counter() - t0

    omegas = np.logspace(-2, 4, args.grid)
    t0 = time.perf_counter()
    g_full = frequency_response(fluid, omegas)
    g_red = frequency_response(res.reduced, omegas)
    fr_s = time.perf_counter() - t0
    err = np.linalg.svd(g_full - g_red, compute_uv=False)[:, 0]
    gain = np.linalg.svd(g_full, compute_uv=False)[:, 0]

    gc, go = res.controllability, res.observability
    rows = [
        ("n_cfd", fluid.n),
        ("inputs x outputs", f"{fluid.m} x {fluid.p}"),
        ("ADI steps (ctrl / obs)", f"{gc.iterations} / {go.iterations}"),
        ("ADI rel. residual (ctrl / obs)", f"{gc.residual:.2e} / {go.residual:.2e}"),
        (
            "rank Zc / Zo (columns before compression)",
            f"{gc.rank} / {go.rank} "
            + f"({gc.columns_before_compression} / {go.columns_before_compression})",
        ),
        ("sparse LU factorisations", res.n_factorizations),
        ("balanced truncation [s]", f"{bt_s:.1f} (target {TARGET_SECONDS:.0f})"),
        ("order at tail_tol", f"{res.order} (tail_tol {args.tail_tol:g})"),
        ("tail ratio sum(hsv[r:])/sum(hsv)", f"{res.tail_ratio:.3e}"),
        ("error bound 2 sum(hsv[r:])", f"{res.error_bound:.4g}"),
        ("max_w sigma(G - G_r) on grid", f"{err.max():.4g} at w = {omegas[err.argmax()]:.3g}"),
        ("error / bound", f"{err.max() / res.error_bound:.3f}"),
        ("max_w sigma(G) on grid", f"{gain.max():.4g}"),
        ("W^T E V - I (max, before correction)", f"{res.biorthogonality_error:.1e}"),
        ("reduced spectral abscissa", f"{res.reduced_spectral_abscissa:.4g}"),
        ("frequency response [s]", f"{fr_s:.1f} ({args.grid} frequencies)"),
    ]
    width = max(len(k) for k, _ in rows)
    print(f"| {'quantity':<{width}} | value |\n|{'-' * (width + 2)}|-------|")
    for key, val in rows:
        print(f"| {key:<{width}} | {val} |")
    print("\nHankel singular values 1-30:")
    for k in range(0, 30, 6):
        print("  " + "  ".join(f"{h:10.4e}" for h in res.hsv[k : k + 6]))

    out = {
        "n_cfd": fluid.n,
        "inputs": fluid.m,
        "outputs": fluid.p,
        "adi_tol": args.adi_tol,
        "tail_tol": args.tail_tol,
        "adi_iterations": {"controllability": gc.iterations, "observability": go.iterations},
        "adi_residual": {"controllability": gc.residual, "observability": go.residual},
        "rank": {"controllability": gc.rank, "observability": go.rank},
        "columns_before_compression": {
            "controllability": gc.columns_before_compression,
            "observability": go.columns_before_compression,
        },
        "n_factorizations": res.n_factorizations,
        "bt_seconds": bt_s,
        "target_seconds": TARGET_SECONDS,
        "load_seconds": load_s,
        "hsv": res.hsv[:60].tolist(),
        "n_hsv": int(res.hsv.size),
        "order": res.order,
        "tail_ratio": res.tail_ratio,
        "error_bound": res.error_bound,
        "hinf_error_on_grid": float(err.max()),
        "hinf_error_omega": float(omegas[err.argmax()]),
        "max_gain_on_grid": float(gain.max()),
        "grid": {"omega_min": 1e-2, "omega_max": 1e4, "points": args.grid},
        "error_curve": err.tolist(),
        "biorthogonality_error": res.biorthogonality_error,
        "reduced_spectral_abscissa": res.reduced_spectral_abscissa,
        "frequency_response_seconds": fr_s,
        "peak_rss_mb": peak_rss_mb(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
