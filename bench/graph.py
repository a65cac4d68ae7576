"""Graph performance: lockstep throughput and realtime loop latency through the full
ROS 2 graph (plant, estimator, mpc, controller, recorder), issue 5 items 4 and 5.

    .venv/bin/python -m bench.graph [--configs single-none,events-none,events-all]
        [--lockstep-duration 60] [--realtime-duration 120] [--skip-realtime]

Each configuration ``<executor>-<compose>`` runs ``scripts/run_graph.sh`` with
``UAV_ROMPC_EXECUTOR=<executor>`` (``single``: rclpy's SingleThreadedExecutor, the
graph as it was; ``events``: rclpy.experimental.EventsExecutor) and ``--compose
<compose>`` (``none``: five processes; ``loop``: estimator, mpc and controller in one
container; ``all``: plant, estimator, mpc and controller in one container; the recorder
always apart):

* lockstep, scenario A, ``--lockstep-duration`` s with the recorder: wall time from
  the plant's first to its last substep (``wall_seconds`` of its last status) and the
  realtime factor; every topic's recorded count is checked (a lost message fails);
* realtime, scenario A at 100 Hz, ``--realtime-duration`` s, disturbances and noise,
  recorder on: deadline misses and the measurement-to-command latency median/p99/max;
  with ``--rt-priority P`` the graph's node processes (not the recorder) run under
  ``SCHED_FIFO`` at priority P (``UAV_ROMPC_RT_PRIORITY``; root or CAP_SYS_NICE).

Every figure is read from the recorded ``/diagnostics`` (``offline.reports.graph_report``)
and carries the load average before and after the run. Writes ``out/bench_graph.json``
(the runs, keeping earlier runs of configurations not run this time) and merges into ``out/bench.json`` (DESIGN.md section 8): the first
configuration listed with ``events`` (the default, ``events-all``) gives
``lockstep_realtime_factor``, ``lockstep_seconds``, ``realtime_latency_ms``,
``realtime_deadline_misses``; the other configurations go under ``graph_peers``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from bench.common import machine, merge_bench_json

ROOT = Path(__file__).resolve().parents[1]
RUN_GRAPH = ROOT / "scripts" / "run_graph.sh"
DEFAULT_CONFIGS = "events-all,events-loop,events-none,single-none"
TARGETS = {"lockstep_realtime_factor": 5.0, "latency_median_ms": 1.0, "latency_p99_ms": 3.0}


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def plant_status(bag: Path) -> dict[str, str]:
    """The plant's last ``/diagnostics`` status in the recording ``bag``."""
    from offline.reports.graph_report import last_statuses

    return next(v for k, v in last_statuses(bag).items() if k.endswith("plant"))


def run_once(
    config: str, mode: str, duration: float, out: Path, bundle: Path, rt_priority: int = 0
) -> dict:
    """One run of run_graph.sh; the plant's last status and the recorded counts."""
    from uav_rompc.mcap_bag import read_bag

    executor, compose = config.split("-")
    env = {**os.environ, "UAV_ROMPC_EXECUTOR": executor}
    env["UAV_ROMPC_RT_PRIORITY"] = str(rt_priority) if rt_priority else ""
    run_out = out / f"{config}_{mode}"
    args = [str(RUN_GRAPH), "--bundle", str(bundle), "--mode", mode]
    args += ["--duration", f"{duration:g}", "--compose", compose, "--out", str(run_out)]
    if mode == "realtime":
        args += ["--disturbances", "on"]
    load_before, t0 = _load(), time.monotonic()
    proc = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
    elapsed, load_after = time.monotonic() - t0, _load()
    result = {
        "config": config,
        "mode": mode,
        "duration_s": duration,
        "rt_priority": rt_priority,
        "command": f"UAV_ROMPC_EXECUTOR={executor} "
        + (f"UAV_ROMPC_RT_PRIORITY={rt_priority} " if rt_priority else "")
        + "scripts/run_graph.sh "
        + " ".join(args[1:]),
        "load_before": load_before,
        "load_after": load_after,
        "script_seconds": round(elapsed, 2),
        "exit_status": proc.returncode,
    }
    if proc.returncode != 0:
        result["error"] = proc.stderr[-2000:]
        return result
    bag = run_out / f"graph_A_{mode}"
    rec = read_bag(bag, decode=False)
    plant = plant_status(bag)
    n = round(duration / 0.01)
    counts = {t: len(m) for t, m in rec.items()}
    result.update(
        wall_seconds=float(plant["wall_seconds"]),
        realtime_factor=float(plant["realtime_factor"]),
        deadline_misses=int(plant["deadline_misses"]),
        latency_ms={k: float(plant[f"latency_ms_{k}"]) for k in ("median", "p99", "max")},
        latency_samples=int(plant["latency_samples"]),
        messages=counts,
    )
    if mode == "lockstep":  # docs/graph.md: what the recording holds
        expected = {"/measurement": n, "/ground_truth": n + 1, "/command": n + 1}
        result["recording_complete"] = all(counts.get(t) == c for t, c in expected.items())
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", default=DEFAULT_CONFIGS)
    parser.add_argument("--lockstep-duration", type=float, default=60.0)
    parser.add_argument("--realtime-duration", type=float, default=120.0)
    parser.add_argument("--skip-realtime", action="store_true")
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO (realtime runs)")
    parser.add_argument("--bundle", type=Path, default=ROOT / "out/controller_bundle.npz")
    parser.add_argument("--out", type=Path, default=ROOT / "out")
    args = parser.parse_args(argv)
    configs = [c.strip() for c in args.configs.split(",") if c.strip()]
    for c in configs:
        ex, _, comp = c.partition("-")
        if ex not in ("events", "single") or comp not in ("none", "loop", "all"):
            parser.error(f"config {c!r} is not <events|single>-<none|loop|all>")
    work = args.out / "bench_graph"
    runs = []
    for config in configs:
        modes = [("lockstep", args.lockstep_duration)]
        if not args.skip_realtime:
            modes.append(("realtime", args.realtime_duration))
        for mode, duration in modes:
            prio = args.rt_priority if mode == "realtime" else 0
            r = run_once(config, mode, duration, work, args.bundle, prio)
            runs.append(r)
            print(json.dumps({k: v for k, v in r.items() if k != "messages"}), flush=True)
    path = args.out / "bench_graph.json"
    earlier = json.loads(path.read_text()).get("runs", []) if path.is_file() else []
    kept = [r for r in earlier if r["config"] not in configs]
    report = {"machine": machine(), "targets": TARGETS, "runs": kept + runs}
    path.write_text(json.dumps(report, indent=2) + "\n")

    def keys_of(config: str) -> dict:
        out: dict = {"graph_config": config}
        for r in runs:
            if r["config"] != config or r["exit_status"] != 0:
                continue
            if r["mode"] == "lockstep":
                out.update(
                    lockstep_realtime_factor=r["realtime_factor"],
                    lockstep_seconds=r["wall_seconds"],
                    lockstep_load_average=r["load_before"],
                    lockstep_recording_complete=r["recording_complete"],
                )
            else:
                out.update(
                    realtime_latency_ms=r["latency_ms"],
                    realtime_deadline_misses=r["deadline_misses"],
                    realtime_substeps=r["latency_samples"],
                    realtime_load_average=r["load_before"],
                    realtime_sched=f"SCHED_FIFO {r['rt_priority']}"
                    if r["rt_priority"]
                    else "SCHED_OTHER",
                )
        return out

    main_config = next((c for c in configs if c.startswith("events")), configs[0])
    keys = keys_of(main_config)
    keys["graph_peers"] = {c: keys_of(c) for c in configs if c != main_config}
    merge_bench_json(args.out / "bench.json", keys)
    failed = [r for r in runs if r["exit_status"] != 0 or not r.get("recording_complete", True)]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
