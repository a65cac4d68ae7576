"""Benchmark of the nonlinear plant's substep (docs/nonlinear.md), per mesh level.

What one substep of :class:`rompc_core.nonlinear_plant.NonlinearPlant` is made of, each
timed in the same run: one evaluation of the nonlinear right-hand side ``g(x, u, d)``
(residual and loads in one pass), one bordered sparse solve with the factorised
``E - h A``, one Jacobian refresh (the exact Jacobian by coloured complex step plus the
factorisation), and whole substeps of a 10 s open-loop flight on a fixed command
sequence that pitches the aircraft by a few degrees (scenario A on the default bundle
reaches 0.9 deg; the closed-loop figures are the ``nonlinear`` report's).
The linear plant's substep (``BackwardEulerPlant`` with the same factorisation) is the
peer: the nonlinear substep costs ``iterations x (rhs + solve)``, the linear one a solve.

Writes ``docs/benchmarks/nonlinear_step.json`` (machine and date) with ``--write-docs``,
else ``out/bench_nonlinear.json``::

    .venv/bin/python -m bench.nonlinear_step                 # levels 1 and 2
    .venv/bin/python -m bench.nonlinear_step --write-docs    # the committed figures
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from bench.common import machine
from offline.artifacts import write_json
from offline.cfd.build import CFDConfig, build_cfd_model
from offline.cfd.mesh import MeshSpec
from offline.fom import assemble_fom
from offline.nonlinear.model import nonlinear_aircraft
from rompc_core.nonlinear_plant import NonlinearPlant
from rompc_core.plant import BackwardEulerPlant
from rompc_core.sparse_lu import grid_permutation

FLIGHT_SECONDS = 10.0


def _ms(samples: list[float]) -> dict[str, float]:
    ms = 1e3 * np.asarray(samples)
    return {"median": float(np.median(ms)), "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max())}  # fmt: skip


def _command(k: int) -> np.ndarray:
    """A command sequence that pitches the aircraft by a few degrees within seconds."""
    t = 0.01 * k
    return np.array([15.0 * np.sin(0.5 * t), 1.5 * np.sin(0.8 * t)])


def level_figures(level: int, cache: str | None) -> dict:
    build = build_cfd_model(CFDConfig(mesh=MeshSpec(level=level)), cache_dir=cache)
    fom = assemble_fom(build.model)
    aircraft = nonlinear_aircraft(build)
    order = grid_permutation(build.mesh.ni, build.mesh.nj)
    plant = NonlinearPlant(aircraft, fom, dt=0.01, order=order)
    linear = BackwardEulerPlant(fom, dt=0.01, lu=plant._trim_lu)
    rng = np.random.default_rng(0)
    x = np.zeros(aircraft.n)
    x[:6] = [1.0, -1.0, np.radians(2.0), 0.5, -0.5, np.radians(1.0)]
    x[6:] = 1e-4 * rng.standard_normal(aircraft.n_fluid)
    rhs, solve = [], []
    for _ in range(30):
        t0 = time.perf_counter()
        g = aircraft.rhs(x, np.ones(2))
        rhs.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        plant._trim_lu.solve(g)
        solve.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    plant.refresh(x, np.ones(2))
    refresh = time.perf_counter() - t0
    steps = round(FLIGHT_SECONDS / 0.01)
    plant.reset(np.zeros(aircraft.n))
    linear.reset(np.zeros(aircraft.n))
    lin_steps, pitch = [], 0.0
    for k in range(steps):
        plant.advance(_command(k))
        pitch = max(pitch, abs(float(plant.measure()[2])))
        t0 = time.perf_counter()
        linear.advance(_command(k))
        lin_steps.append(time.perf_counter() - t0)
    return {
        "level": level,
        "n_cfd": build.mesh.n_cfd,
        "rhs_ms": _ms(rhs),
        "solve_ms": _ms(solve),
        "refresh_s": refresh,
        "substep_ms": _ms(plant.step_seconds),
        "newton_iterations_mean": float(np.mean(plant.iterations)),
        "refreshes": plant.refreshes,
        "max_pitch_deg": float(np.degrees(pitch)),
        "linear_substep_ms": _ms(lin_steps),
        "flight_seconds": FLIGHT_SECONDS,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--cache", default=".cache/offline")
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args(argv)
    rows = [level_figures(level, args.cache) for level in args.levels]
    result = {
        "what": "nonlinear plant substep (rompc_core.nonlinear_plant), one run per level",
        "machine": machine(),
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "levels": rows,
    }
    path = Path("docs/benchmarks/nonlinear_step.json" if args.write_docs else "out")
    if not args.write_docs:
        path = path / "bench_nonlinear.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, result)
    for r in rows:
        print(
            f"level {r['level']} (n_cfd {r['n_cfd']}): rhs {r['rhs_ms']['median']:.2f} ms, "
            f"solve {r['solve_ms']['median']:.2f} ms, refresh {r['refresh_s']:.2f} s, substep "
            f"{r['substep_ms']['median']:.1f} ms median ({r['newton_iterations_mean']:.2f} "
            f"iterations, {r['refreshes']} refreshes, pitch up to {r['max_pitch_deg']:.1f} deg), "
            "linear substep "
            f"{r['linear_substep_ms']['median']:.2f} ms"
        )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
