"""Benchmark of the CFD stage: mesh + steady solve + trim + linearisation per mesh level.

Each level runs in its own process so that its peak resident memory is its own.
Prints a Markdown table and writes ``out/bench_cfd.json``::

    .venv/bin/python -m bench.cfd_build              # levels 1-4
    .venv/bin/python -m bench.cfd_build --levels 1 2 # a subset

Targets (issue: CFD model): default level (2) in 120 s or less, peak RSS under 4 GB.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

TARGET_SECONDS = 120.0
TARGET_RSS_MB = 4096.0


def one_level(level: int) -> dict:
    """Build the model of ``level`` without cache; return timings (runs in the child)."""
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--out", default="out/bench_cfd.json")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one is not None:
        print(json.dumps(one_level(args.one)))
        return 0
    rows = []
    for level in args.levels:
        proc = subprocess.run(
            [sys.executable, "-m", "bench.cfd_build", "--one", str(level)],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            print(proc.stderr, file=sys.stderr)
            return proc.returncode
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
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
        "machine": {
            "cpu_count": __import__("os").cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
        },
        "levels": rows,
        "target_seconds_default_level": TARGET_SECONDS,
        "target_peak_rss_mb_default_level": TARGET_RSS_MB,
    }
    if default:
        result["default_level_meets_targets"] = (
            default["seconds"] <= TARGET_SECONDS and default["peak_rss_mb"] <= TARGET_RSS_MB
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
