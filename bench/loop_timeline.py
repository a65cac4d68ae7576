"""Where the realtime loop's latency goes: every callback of the composed graph, timed.

    .venv/bin/python -m bench.loop_timeline [--duration 20] [--rt-priority 50]

Flies scenario A in realtime through ``scripts/run_graph.sh --compose all`` (plant,
estimator, MPC and controller in one container, the recorder apart; disturbances and
noise on), with the container's callbacks wrapped to note their start and end
(``time.monotonic``; the wrapper adds its own small cost). Per substep it follows the chain from the plant's
tick to the callback that receives the command, and prints the median and p90 of each
callback's duration and of the gaps between them (the executor taking the next
message), how often each chain occurred, and the plant's own latency figures from the
recording. Writes ``out/bench_loop_timeline.json``. This is the evidence behind
docs/benchmarks.md, "Loop latency"; the figures of record are ``bench.graph``'s
(untraced, 120 s).
"""

from __future__ import annotations

import argparse
import atexit
import collections
import itertools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import machine
from bench.graph import plant_status

ROOT = Path(__file__).resolve().parents[1]
RUN_GRAPH = ROOT / "scripts" / "run_graph.sh"
EVENTS_ENV = "UAV_ROMPC_TIMELINE"  # where the traced container writes its events

# (module:class, method, label) of the callbacks on or near the loop's path
TRACED = [
    ("fom_sim.plant_node:PlantNode", "_tick", "plant tick"),
    ("fom_sim.plant_node:PlantNode", "_on_command", "plant command"),
    ("uav_rompc.estimator_node:EstimatorNode", "_on_applied", "estimator applied"),
    ("uav_rompc.estimator_node:EstimatorNode", "_on_measurement", "estimator measurement"),
    ("uav_rompc.controller_node:ControllerNode", "_on_estimate", "controller estimate"),
    ("uav_rompc.controller_node:ControllerNode", "_on_nominal_input", "controller plan"),
    ("uav_rompc.mpc_node:MPCNode", "_solve_due", "mpc solve"),
    ("msgs_util.graph_node:GraphNode", "publish_status", "status"),
    ("msgs_util.graph_node:GraphNode", "_publish_pending", "deferred publish"),
]
START, END = "plant tick", "plant command"


def traced_container() -> int:
    """The ``container`` entry point with every :data:`TRACED` callback timed."""
    import importlib

    from uav_rompc import container

    events: list[tuple[str, float, float]] = []
    for target, method, label in TRACED:
        module, cls_name = target.split(":")
        cls = getattr(importlib.import_module(module), cls_name)
        inner = getattr(cls, method)

        def timed(self, *args, _inner=inner, _label=label, **kwargs):
            t0 = time.monotonic()
            try:
                return _inner(self, *args, **kwargs)
            finally:
                events.append((_label, t0, time.monotonic()))

        setattr(cls, method, timed)
    path = os.environ[EVENTS_ENV]
    atexit.register(lambda: Path(path).write_text(json.dumps(events)))
    return container.main()


def chains(events: list) -> tuple[collections.Counter, dict[str, list[float]], list[float]]:
    """Per substep: the callbacks from a plant tick to the plant's command callback.

    Returns how often each chain occurred, the durations (``dur <label>``) and gaps
    (``<a> -> <b>``, end of a to start of b) in seconds, and tick-to-command times.
    """
    events = sorted(events, key=lambda e: e[1])
    seen: collections.Counter = collections.Counter()
    spans: dict[str, list[float]] = collections.defaultdict(list)
    tick_to_command: list[float] = []
    i = 0
    while i < len(events):
        if events[i][0] != START:
            i += 1
            continue
        path = [events[i]]
        j = i + 1
        while j < len(events) and events[j][0] != START:
            path.append(events[j])
            if events[j][0] == END:
                break
            j += 1
        if path[-1][0] == END:
            seen[tuple(e[0] for e in path)] += 1
            tick_to_command.append(path[-1][1] - path[0][1])
            for a, b in itertools.pairwise(path):
                spans[f"{a[0]} -> {b[0]}"].append(b[1] - a[2])
            for e in path:
                spans[f"dur {e[0]}"].append(e[2] - e[1])
        i = j
    return seen, spans, tick_to_command


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--rt-priority", type=int, default=50, help="SCHED_FIFO; 0: off")
    parser.add_argument("--bundle", type=Path, default=ROOT / "out/controller_bundle.npz")
    parser.add_argument("--out", type=Path, default=ROOT / "out")
    args = parser.parse_args(argv)
    venv_bin = Path(sys.executable).parent
    with tempfile.TemporaryDirectory(prefix="loop_timeline_") as tmp:
        bin_dir, events_path = Path(tmp) / "bin", Path(tmp) / "events.json"
        bin_dir.mkdir()
        for exe in ("plant", "estimator", "mpc", "controller", "recorder"):
            (bin_dir / exe).symlink_to(venv_bin / exe)
        container = bin_dir / "container"
        container.write_text(
            f"#!{sys.executable}\nfrom bench.loop_timeline import traced_container\n"
            "raise SystemExit(traced_container())\n"
        )
        container.chmod(0o755)
        env = {
            **os.environ,
            "UAV_ROMPC_BIN_DIR": str(bin_dir),
            "UAV_ROMPC_RT_PRIORITY": str(args.rt_priority) if args.rt_priority else "",
            EVENTS_ENV: str(events_path),
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
        }
        run_out = Path(tmp) / "run"
        cmd = [str(RUN_GRAPH), "--bundle", str(args.bundle), "--mode", "realtime"]
        cmd += ["--duration", f"{args.duration:g}", "--compose", "all", "--out", str(run_out)]
        cmd += ["--disturbances", "on"]
        load = [round(v, 2) for v in os.getloadavg()]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0 or not events_path.exists():
            print(proc.stderr[-3000:], file=sys.stderr)
            return 1
        events = json.loads(events_path.read_text())
        plant = plant_status(run_out / "graph_A_realtime")
    seen, spans, tick_to_command = chains(events)
    table = {
        key: {
            "median_ms": float(np.median(v) * 1e3),
            "p90_ms": float(np.percentile(v, 90) * 1e3),
            "n": len(v),
        }
        for key, v in sorted(spans.items())
    }
    result = {
        "machine": machine(),
        "command": "python -m bench.loop_timeline " + " ".join(argv or sys.argv[1:]),
        "load_before": load,
        "duration_s": args.duration,
        "rt_priority": args.rt_priority,
        "plant_latency_ms": {k: float(plant[f"latency_ms_{k}"]) for k in ("median", "p99", "max")},
        "deadline_misses": int(plant["deadline_misses"]),
        "tick_to_command_ms_median": float(np.median(tick_to_command) * 1e3),
        "chains": [{"count": c, "callbacks": list(s)} for s, c in seen.most_common(5)],
        "spans": table,
    }
    lat = result["plant_latency_ms"]
    print(
        f"plant: measurement -> command latency median {lat['median']:.3f} ms, p99 "
        f"{lat['p99']:.3f}, max {lat['max']:.3f}; {result['deadline_misses']} deadline misses "
        f"(load {load[0]}, traced)"
    )
    print(f"tick -> command callback: median {result['tick_to_command_ms_median']:.3f} ms")
    for chain in result["chains"]:
        print(f"{chain['count']:6d} x  " + " | ".join(chain["callbacks"]))
    print(f"{'span':48s} {'median ms':>10s} {'p90 ms':>8s} {'n':>6s}")
    for key, row in table.items():
        print(f"{key:48s} {row['median_ms']:10.3f} {row['p90_ms']:8.3f} {row['n']:6d}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_loop_timeline.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
