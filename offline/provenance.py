"""Where a result was measured: the machine description that benchmark and campaign
result files carry (DESIGN.md section 8: committed results name machine and date)."""

from __future__ import annotations

import os
import platform
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path


def machine(packages: tuple[str, ...] = ()) -> dict:
    """Date (UTC), Python, CPU, platform, load average at the time of the call and the
    installed versions of ``packages`` (distribution names; None when not installed)."""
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
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "versions": versions,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
