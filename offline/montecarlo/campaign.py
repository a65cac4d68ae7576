"""The whole Monte Carlo command: spec, store, runs, aggregation, report files."""

from __future__ import annotations

import logging
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from offline.artifacts import write_json, write_text
from offline.montecarlo.report import FIGURE, aggregate, markdown, plot_margins
from offline.montecarlo.runner import CampaignResult, run_campaign
from offline.montecarlo.spec import DEFAULT_RUNS, CampaignSpec, bundle_digest, code_digest
from offline.montecarlo.store import CampaignStore
from offline.provenance import machine
from offline.synthesis.handover import handover_certificate
from rompc_core.controller_bundle import ControllerBundle, load_controller_bundle

log = logging.getLogger(__name__)
JSON_NAME = "montecarlo.json"
MD_NAME = "montecarlo.md"
RUNS_FOLDER = "montecarlo_runs"
# the packages whose versions the result names (the solvers and the cluster)
VERSIONS = ("numpy", "scipy", "daqp", "highspy", "osqp", "dask", "distributed")


def montecarlo(
    bundle: ControllerBundle | str | Path,
    out_dir: str | Path,
    *,
    scenarios: tuple[str, ...] = ("A", "B"),
    runs: int = DEFAULT_RUNS,
    vertex_fraction: float = 0.25,
    duration: float = 40.0,
    base_seed: int = 0,
    workers: int = 2,
    scheduler: str | None = None,
    campaign_dir: str | Path | None = None,
    progress: bool = True,
    on_record=None,
) -> tuple[dict[str, Any], CampaignResult]:
    """Run (or resume) a campaign and write ``montecarlo.json``, ``montecarlo.md`` and
    ``montecarlo_margins.png`` into ``out_dir``; the summary and the raw result.

    Run records go to ``campaign_dir`` (default ``out_dir/montecarlo_runs/<spec hash>``).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    bundle_path = None
    if not isinstance(bundle, ControllerBundle):
        bundle_path = str(bundle)
        bundle = load_controller_bundle(bundle)
    spec = CampaignSpec(
        bundle_digest=bundle_digest(bundle),
        code_digest=code_digest(),
        scenarios=tuple(scenarios),
        runs=runs,
        vertex_fraction=vertex_fraction,
        duration=duration,
        base_seed=base_seed,
    )
    root = Path(campaign_dir) if campaign_dir is not None else out / RUNS_FOLDER / spec.hash()
    store = CampaignStore(root, spec)
    for name in (JSON_NAME, MD_NAME):  # a failed campaign must not leave an old report
        (out / name).unlink(missing_ok=True)
    result = run_campaign(
        spec,
        bundle,
        store,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        on_record=on_record,
    )
    summary = aggregate(result.records, bundle)
    if "B" in spec.scenarios:  # the proof beside the sampling (offline.synthesis.handover)
        summary["handover"] = handover_certificate(bundle).as_dict()
        summary["guarantee_holds"] = summary["guarantee_holds"] and summary["handover"]["holds"]
    meta = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(VERSIONS),
        "campaign_hash": spec.hash(),
        "campaign_dir": str(root),
        "bundle": bundle_path,
        "bundle_digest": spec.bundle_digest,
        "bundle_config_hash": bundle.config_hash,
        "code_digest": spec.code_digest,
        "scenarios": list(spec.scenarios),
        "runs_per_scenario": spec.runs,
        "vertex_fraction": spec.vertex_fraction,
        "duration": spec.duration,
        "base_seed": spec.base_seed,
        "executed": len(result.executed),
        "reused": len(result.reused),
        "workers": result.workers,
        "scheduler": result.scheduler,
        "wall_seconds": time.perf_counter() - t0,
        "run_wall_seconds_sum": float(sum(r["wall_seconds"] for r in result.records)),
        "figure": FIGURE,
    }
    summary["meta"] = meta
    out.mkdir(parents=True, exist_ok=True)
    plot_margins(result.records, bundle, out / FIGURE)
    write_text(out / MD_NAME, "# uav-rompc Monte Carlo\n\n" + markdown(summary, meta))
    write_json(out / JSON_NAME, summary)
    log.info(
        "monte carlo: %d runs, %d violations, %d wave-offs, worst row ratio %.3f; wrote %s",
        summary["runs"],
        summary["violations"],
        summary["waveoffs"],
        max((r["max_observed_over_bound"] or 0.0) for r in summary["rows"]),
        out / JSON_NAME,
    )
    return summary, result
