"""Benchmark of model interface (b): the heated plate through the generic-plant job.

For each grid, the consistent-mass plate of ``offline.model_import.examples`` (its
Dirichlet rows eliminated in general index-1 form, a feed-through D) is written to a
``.mat`` file as a user would, with a spec; then ``python -m offline.cli run --model
FILE --spec SPEC --no-cache`` runs in its own process: the reduction, the gains, the
bounds, the terminal set, the bundle and the scenario. Wall time, peak RSS and the
stage times come from that process; the guarantee's figures from its report::

    .venv/bin/python -m bench.lti_plate                 # 100 x 100 and 200 x 200
    .venv/bin/python -m bench.lti_plate --grids 50 100  # other sizes
    .venv/bin/python -m bench.lti_plate --out docs/benchmarks/lti_plate.json

Prints a Markdown table and writes the JSON (with ``meta.machine`` and ``meta.date``).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

SPEC = {
    "model": {"disturbance_cols": [1]},
    "inputs": {"box": [1.0]},
    "outputs": {"noise": [0.002] * 4, "constrained": [0, 3], "box": [0.8, 0.6]},
    "disturbance": {"box": [0.2]},
    "weights": {"outputs": [10.0, 1.0, 1.0, 10.0], "inputs": [1.0], "state": 1e-6},
    "control": {"dt": 0.05, "substeps": 5, "horizon": 20, "tau": 100},
    "rom": {"tail_tol": 1e-5},
    "scenario": {"steady_input": [0.7], "duration": 10.0},
}


def write_case(nx: int, folder: Path) -> tuple[Path, Path]:
    import numpy as np
    import scipy.io as sio
    import yaml

    from offline.model_import.examples import heat_plate

    plate = heat_plate(nx, nx)
    model, spec = folder / f"plate{nx}.mat", folder / f"plate{nx}.yaml"
    sio.savemat(
        model, {"E": plate.E, "A": plate.A, "B": np.hstack([plate.B, plate.Bw]), "C": plate.C}
    )
    spec.write_text(yaml.safe_dump(SPEC))
    return model, spec


def run_case(nx: int, folder: Path) -> dict:
    model, spec = write_case(nx, folder)
    out = folder / f"out{nx}"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "offline.cli", "run", "--model", str(model), "--spec",
         str(spec), "--out", str(out), "--no-cache"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"plate {nx}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    report = json.loads((out / "report.json").read_text())
    sc = report["scenario"]
    return {
        "grid": nx,
        "n": report["model"]["n"],
        "n_rom": report["rom"]["n_rom"],
        "wall_seconds": wall,
        "peak_rss_mb_children": rss,  # the largest of the cases run so far
        "stage_seconds": report["meta"]["stage_seconds"],
        "tightening": {r["name"]: r["difference"] for r in report["tightening"]["rows"]},
        "max_abs_error_over_bound": max(sc["max_abs_error_over_bound"].values()),
        "max_abs_output_over_constraint": max(sc["max_abs_output_over_constraint"].values()),
        "plans_ok": sc["plans_ok"],
        "plans": sc["plans"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--grids", type=int, nargs="+", default=[100, 200])
    parser.add_argument("--out", default="out/bench_lti_plate.json")
    args = parser.parse_args(argv)
    from bench.common import machine

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for nx in args.grids:
            rows.append(run_case(nx, Path(tmp)))
            r = rows[-1]
            print(
                f"| {nx} x {nx} | {r['n']:,} | {r['n_rom']} | {r['wall_seconds']:.1f} | "
                f"{r['stage_seconds']['responses']:.1f} | {r['peak_rss_mb_children']:.0f} | "
                f"{r['max_abs_error_over_bound']:.3f} |",
                flush=True,
            )
    result = {
        "cases": rows,
        "spec": SPEC,
        "meta": {
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": machine(),
            "command": "python -m bench.lti_plate " + " ".join(argv or sys.argv[1:]),
        },
    }
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_suffix(".json.tmp")
    tmp_path.write_text(json.dumps(result, indent=2) + "\n")
    tmp_path.replace(path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
