"""What every benchmark shares: the machine description and the merge into
``out/bench.json`` (DESIGN.md section 8), written atomically."""

from __future__ import annotations

import json
import os
import platform
from importlib import metadata
from pathlib import Path


def machine(packages: tuple[str, ...] = ()) -> dict:
    """Python, CPU, platform, load average at the time of the call and the installed
    versions of ``packages`` (distribution names; None when not installed)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions: dict[str, str | None] = {}
    for name in packages:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "versions": versions,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def merge_bench_json(path: str | Path, keys: dict) -> None:
    """Set ``keys`` in the JSON object at ``path`` (other benches' keys are kept).

    Each bench owns its keys: its figures (``mpc_step_ms`` ...) and its peers'
    (``mpc_peers`` ...).  Benches run one after another; there is no lock.

    Written to a temporary file and renamed, so an interrupted bench never leaves a
    half-written ``bench.json``; an unreadable existing file is an error, not silently
    replaced.
    """
    path = Path(path)
    data: dict = {}
    if path.is_file():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(
                f"{path} is not valid JSON ({exc}); remove it to start afresh"
            ) from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path} must hold a JSON object, found {type(data).__name__}")
    data.update(keys)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)
