"""Benchmark of the whole offline pipeline (issue: offline synthesis): the main job from an
empty cache, CFD build included, in a child process; wall time, peak RSS, stage times.

    .venv/bin/python -m bench.pipeline            # default configuration, --quick main job
    .venv/bin/python -m bench.pipeline --full     # with the mesh-convergence levels

Writes ``out/bench_pipeline.json``, the ``offline_seconds`` key of ``out/bench.json`` and
prints a table. Targets: 5 minutes or less (issue 5; issue 3 asked for 10), peak memory
under 8 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.common import machine, merge_bench_json

TARGET_SECONDS = 300.0
TARGET_RSS_MB = 8192.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="include mesh-convergence levels")
    parser.add_argument("--out", default="out", help="folder of bench_pipeline.json")
    parser.add_argument("--bench-json", default="out/bench.json", help="merged bench summary")
    args = parser.parse_args(argv)
    load_before = list(os.getloadavg())
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "offline.cli",
            "run",
            "--cache",
            str(Path(tmp) / "cache"),
            "--out",
            str(Path(tmp) / "out"),
        ]
        if not args.full:
            cmd.append("--quick")
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, check=False, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            print(proc.stderr[-4000:], file=sys.stderr)
            return proc.returncode
        rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        report = json.loads((Path(tmp) / "out" / "report.json").read_text())
    stages = report["meta"]["stage_seconds"]
    result = {
        "offline_seconds": wall,
        "peak_rss_mb": rss_mb,
        "stage_seconds": stages,
        "target_seconds": TARGET_SECONDS,
        "target_rss_mb": TARGET_RSS_MB,
        "quick": not args.full,
        "machine": machine(),
        "load_before": load_before,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_pipeline.json").write_text(json.dumps(result, indent=2))
    merge_bench_json(
        args.bench_json,
        {"offline_seconds": wall, "offline_stage_seconds": stages, "offline_quick": not args.full},
    )
    print("| stage | seconds |\n|---|---|")
    for name, sec in stages.items():
        print(f"| {name} | {sec:.1f} |")
    print(f"| **total (wall, empty cache)** | **{wall:.1f}** (target {TARGET_SECONDS:.0f}) |")
    print(f"\npeak RSS {rss_mb:.0f} MB (target {TARGET_RSS_MB:.0f} MB)")
    return 0 if wall <= TARGET_SECONDS and rss_mb <= TARGET_RSS_MB else 1


if __name__ == "__main__":
    sys.exit(main())
