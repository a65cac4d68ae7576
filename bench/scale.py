"""Scaling of the offline pipeline with the CFD model's size (issue 15, item 6).

Per mesh level of the 2-D section (n_CFD = 10,240 * 4^(level - 2): 10k, 41k, 164k, 655k,
2.6M), the main job ``offline.cli run --quick --level L`` from an empty cache in a child
process, and per stage its wall time (the report's own stage times) and its peak
memory: the resident set of the child and all its descendants (dask workers, LP pools),
sampled every 0.2 s with psutil and attributed to the stage whose ``stage NAME`` log line
came last.  Then, on the same cached CFD model, the ROM stage with the snapshot method
(``rom.method = frequency_pod``) on a LocalCluster of 1 and of 2 workers.

A size whose job fails or passes ``--timeout`` is a row with its ``status`` (the stage
it reached), not an abort.  Fits ``log t = a + p log n`` per stage over the sizes that
completed it, writes ``OUT/bench_scale.json`` (machine, date, command) and the log-log
plot ``OUT/bench_scale.png``, and prints the table::

    .venv/bin/python -m bench.scale                    # every level 2..6
    .venv/bin/python -m bench.scale --max-n 50000      # 10k and 41k: minutes
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Self

import numpy as np
import psutil

from bench.common import write_result

STAGES = ("cfd", "rom", "controller", "scenarios")
MARKER = re.compile(r"\bstage (cfd|rom|controller|scenarios)\b")
SAMPLE_SECONDS = 0.2
N_LEVEL2 = 10_240


def n_cfd(level: int) -> int:
    """The section's unknowns at ``level`` (the O-grid doubles both ways per level)."""
    return N_LEVEL2 * 4 ** (level - 2)


class TreeMemory:
    """Peak resident memory of a process and its descendants, per stage."""

    def __init__(self, pid: int) -> None:
        self.root = psutil.Process(pid)
        self.stage = "start"
        self.peak_mb: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _rss_mb(self) -> float:
        total = 0
        for proc in [self.root, *self.root.children(recursive=True)]:
            try:
                total += proc.memory_info().rss
            except psutil.Error:  # ended between the listing and the read
                pass
        return total / 2**20

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                rss = self._rss_mb()
            except psutil.Error:
                return
            self.peak_mb[self.stage] = max(self.peak_mb.get(self.stage, 0.0), rss)
            self._stop.wait(SAMPLE_SECONDS)

    def __enter__(self) -> Self:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def run_stages(cmd: list[str], env: dict, timeout: float) -> tuple[int | None, dict, str]:
    """Run the job; ``(returncode or None on timeout, peak MB per stage, last stage)``."""
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env
    )
    deadline = time.monotonic() + timeout
    with TreeMemory(proc.pid) as memory:
        timer = threading.Timer(timeout, proc.kill)
        timer.start()
        try:
            for line in proc.stderr:
                found = MARKER.search(line)
                if found:
                    memory.stage = found.group(1)
            proc.wait()
        finally:
            timer.cancel()
    code = None if time.monotonic() >= deadline and proc.returncode != 0 else proc.returncode
    return code, memory.peak_mb, memory.stage


def snapshot_rom_seconds(level: int, cache: str, workers: int) -> dict:
    """The ROM stage by ``frequency_pod`` on ``workers`` LocalCluster workers (in the
    child; the CFD model from ``cache``, the reduction itself not cached)."""
    from offline.aero_model import model_from_cfd
    from offline.cfd.build import build_cfd_model, peak_rss_mb
    from offline.config import cfd_model_config_from_dict, synthesis_config_from_dict
    from offline.dask_cluster import ClusterSpec
    from offline.synthesis.rom_stage import build_rom_stage

    data = {"cfd": {"model": "section2d"}, "mesh": {"level": level}}
    data["rom"] = {"method": "frequency_pod"}
    model = model_from_cfd(build_cfd_model(cfd_model_config_from_dict(data), cache_dir=cache))
    t0 = time.perf_counter()
    synthesis = synthesis_config_from_dict(data, model="section2d")
    stage = build_rom_stage(model, synthesis, None, ClusterSpec(workers))
    return {
        "workers": workers,
        "seconds": time.perf_counter() - t0,
        "order": int(stage.rom.Ar.shape[0]),
        "peak_rss_mb_client": peak_rss_mb(),
    }


def one_size(level: int, timeout: float, snapshot_workers: list[int]) -> dict:
    """Everything measured at ``level`` (in this process, each job in a child)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    row: dict = {"level": level, "n_cfd": n_cfd(level)}
    with tempfile.TemporaryDirectory() as tmp:
        cache, out = Path(tmp) / "cache", Path(tmp) / "out"
        cmd = [sys.executable, "-m", "offline.cli", "run", "--quick", "--level", str(level)]
        cmd += ["--set", "cfd.model=section2d"]  # the section's levels (issue 15)
        cmd += ["--cache", str(cache), "--out", str(out)]
        t0 = time.perf_counter()
        code, peak, last = run_stages(cmd, env, timeout)
        row["wall_seconds"] = time.perf_counter() - t0
        row["peak_rss_mb"] = peak
        if code == 0 or code == 3:  # 3: a scenario without a first plan, still reported
            report = json.loads((out / "report.json").read_text())
            row["status"] = "done" if code == 0 else "done (a first QP infeasible)"
            row["stage_seconds"] = report["meta"]["stage_seconds"]
            row["cfd_stage_seconds"] = report["cfd"].get("stage_seconds", {})
            row["tightening_seconds"] = report["tightening"]["seconds"]
        else:
            why = "timeout" if code is None else f"exit {code}"
            row["status"] = f"{why} in stage {last}"
            return row
        row["snapshot_rom"] = []
        for workers in snapshot_workers:
            child = [sys.executable, "-m", "bench.scale", "--one-rom", str(level), str(cache)]
            child += [str(workers)]
            done = subprocess.run(
                child, check=False, capture_output=True, text=True, env=env, timeout=timeout
            )
            if done.returncode != 0:
                row["snapshot_rom"].append({"workers": workers, "error": done.stderr[-500:]})
            else:
                row["snapshot_rom"].append(json.loads(done.stdout.strip().splitlines()[-1]))
    return row


def fitted_exponents(rows: list[dict]) -> dict[str, float | None]:
    """``p`` of ``t ~ n^p`` per stage, least squares in log-log over the sizes that
    completed it (None with fewer than two)."""
    out: dict[str, float | None] = {}
    for stage in STAGES:
        pts = [
            (r["n_cfd"], r["stage_seconds"][stage])
            for r in rows
            if r.get("stage_seconds", {}).get(stage)
        ]
        if len(pts) < 2:
            out[stage] = None
            continue
        n, t = np.log(np.array(pts, dtype=float)).T
        out[stage] = float(np.polyfit(n, t, 1)[0])
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_t, ax_m) = plt.subplots(1, 2, figsize=(10, 4))
    for stage in STAGES:
        done = [r for r in rows if r.get("stage_seconds", {}).get(stage)]
        if done:
            ax_t.loglog([r["n_cfd"] for r in done], [r["stage_seconds"][stage] for r in done],
                        "o-", label=stage)  # fmt: skip
        mem = [r for r in rows if stage in r.get("peak_rss_mb", {})]
        if mem:
            ax_m.loglog([r["n_cfd"] for r in mem], [r["peak_rss_mb"][stage] for r in mem],
                        "o-", label=stage)  # fmt: skip
    ax_t.set(xlabel="n_CFD", ylabel="stage wall time (s)", title="time per stage")
    ax_m.set(xlabel="n_CFD", ylabel="peak RSS, job and workers (MB)", title="memory per stage")
    for ax in (ax_t, ax_m):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[2, 3, 4, 5, 6])
    parser.add_argument("--max-n", type=int, default=None, help="skip sizes above N")
    parser.add_argument("--timeout", type=float, default=3600.0, help="seconds per job")
    parser.add_argument("--snapshot-workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--out", default="out")
    parser.add_argument("--one-rom", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one_rom is not None:
        level, cache, workers = args.one_rom
        print(json.dumps(snapshot_rom_seconds(int(level), cache, int(workers))))
        return 0
    if any(level < 0 for level in args.levels):
        parser.error("--levels: mesh levels are >= 0")
    levels = [lv for lv in args.levels if args.max_n is None or n_cfd(lv) <= args.max_n]
    if not levels:
        parser.error(f"--max-n {args.max_n}: no level is that small (level 2 is {N_LEVEL2:,})")
    print(
        "| n_CFD | status | "
        + " | ".join(f"{s} s / MB" for s in STAGES)
        + " | snapshot ROM s (workers) |"
    )
    print("|---|---|" + "---|" * (len(STAGES) + 1))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for level in levels:
        row = one_size(level, args.timeout, args.snapshot_workers)
        rows.append(row)
        # after every size, so that a stopped run keeps the sizes it finished
        write_result(out, "bench.scale", argv, sizes=rows, exponents=fitted_exponents(rows))
        cells = []
        for stage in STAGES:
            sec = row.get("stage_seconds", {}).get(stage)
            mem = row["peak_rss_mb"].get(stage)
            cells.append(
                ("-" if sec is None else f"{sec:.0f}")
                + " / "
                + ("-" if mem is None else f"{mem:.0f}")
            )
        snap = ", ".join(
            f"{s['seconds']:.0f} ({s['workers']})"
            for s in row.get("snapshot_rom", [])
            if "seconds" in s
        )
        print(
            f"| {row['n_cfd']:,} | {row['status']} | " + " | ".join(cells) + f" | {snap} |",
            flush=True,
        )
    exponents = fitted_exponents(rows)
    plot(rows, out / "bench_scale.png")
    path = write_result(out, "bench.scale", argv, sizes=rows, exponents=exponents)
    print(f"written {path} and {out / 'bench_scale.png'}; exponents {exponents}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
