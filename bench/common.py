"""What every benchmark shares: the machine description (:func:`offline.provenance.machine`)
and the merge into ``out/bench.json`` (DESIGN.md section 8), written atomically."""

from __future__ import annotations

import json
from pathlib import Path

from offline.provenance import machine

__all__ = ["machine", "merge_bench_json"]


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
