"""Monte Carlo campaign (issue 6 item 7): seeding by key, dask vs serial records,
resume after an interruption, spec mismatches and bad CLI input, and the guarantee on
a small campaign of the level-1 bundle."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from offline import cli, dask_cluster
from offline.montecarlo.report import aggregate, confidence, markdown
from offline.montecarlo.run import run_one
from offline.montecarlo.runner import run_campaign
from offline.montecarlo.spec import (
    CampaignSpec,
    SpecError,
    bundle_digest,
    code_digest,
    draw_mode,
    run_seed,
)
from offline.montecarlo.store import CampaignStore
from offline.reports.scenario_report import NAMES
from rompc_core.controller_bundle import save_controller_bundle

ROOT = Path(__file__).resolve().parents[1]
SHORT = 1.0  # s after t = 0: enough to exercise the loop, short enough for unit tests


def _spec(b, **kw):
    return CampaignSpec(bundle_digest=bundle_digest(b), code_digest=code_digest(), **kw)


@pytest.fixture(scope="module")
def bundle_file(bundle_level1, tmp_path_factory):
    """The level-1 bundle as a file, for the command line."""
    path = tmp_path_factory.mktemp("mc_bundle") / "controller_bundle.npz"
    save_controller_bundle(path, bundle_level1.arrays, bundle_level1.meta, bundle_level1.config)
    return path


@pytest.mark.parametrize("fraction", [0.0, 0.25, 0.3, 1.0])
def test_vertex_runs_are_the_fraction_of_every_prefix(fraction):
    modes = [draw_mode(i, fraction) for i in range(200)]
    for n in (1, 7, 50, 200):
        assert modes[:n].count("vertices") == int(np.floor(n * fraction + 1e-12)), (n, fraction)


def test_seeds_depend_on_the_key_only():
    keys = [(s, i) for s in ("A", "B") for i in range(100)]
    seeds = [run_seed(0, s, i) for s, i in keys]
    assert len(set(seeds)) == len(keys)
    assert run_seed(0, "A", 7) == run_seed(0, "A", 7)
    assert run_seed(1, "A", 7) != run_seed(0, "A", 7)


def test_records_are_identical_for_one_and_two_workers_and_serially(bundle_level1, tmp_path):
    spec = _spec(bundle_level1, scenarios=("A",), runs=3, duration=SHORT, vertex_fraction=0.5)
    results = {}
    for workers in (0, 1, 2):
        store = CampaignStore(tmp_path / f"w{workers}", spec)
        res = run_campaign(spec, bundle_level1, store, workers=workers, progress=False)
        assert len(res.executed) == 3 and res.workers == workers
        results[workers] = [r["result"] for r in res.records]
    assert results[1] == results[0]
    assert results[2] == results[0]
    # the draws really differ between runs (so equality is not trivial)
    assert len({json.dumps(r["max_abs_error_over_bound"]) for r in results[0]}) == 3
    assert [r["draws"] for r in results[0]] == ["uniform", "vertices", "uniform"]


def test_an_interrupted_campaign_resumes_without_redoing_finished_runs(bundle_level1, tmp_path):
    spec = _spec(bundle_level1, scenarios=("A",), runs=4, duration=SHORT)
    store = CampaignStore(tmp_path / "c", spec)
    flown = []

    def stop_after_two(rec):
        flown.append(rec["index"])
        if len(flown) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(
            spec, bundle_level1, store, workers=0, progress=False, on_record=stop_after_two
        )
    assert sorted(p.name for p in (tmp_path / "c" / "A").iterdir()) == ["00000.json", "00001.json"]
    assert not list((tmp_path / "c").rglob("*.part"))
    mtimes = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "c" / "A").iterdir()}

    res = run_campaign(
        spec, bundle_level1, CampaignStore(tmp_path / "c", spec), workers=0, progress=False
    )
    assert res.reused == [("A", 0), ("A", 1)]
    assert res.executed == [("A", 2), ("A", 3)]
    for name, t in mtimes.items():
        assert (tmp_path / "c" / "A" / name).stat().st_mtime_ns == t
    # more runs later: only the new ones are flown
    more = _spec(bundle_level1, scenarios=("A",), runs=5, duration=SHORT)
    res5 = run_campaign(
        more, bundle_level1, CampaignStore(tmp_path / "c", more), workers=0, progress=False
    )
    assert res5.executed == [("A", 4)] and len(res5.reused) == 4
    assert [r["result"] for r in res5.records[:4]] == [r["result"] for r in res.records]


def test_a_folder_of_another_spec_is_an_error_naming_what_differs(bundle_level1, tmp_path):
    spec = _spec(bundle_level1, runs=2, duration=SHORT)
    CampaignStore(tmp_path / "c", spec)
    other = _spec(bundle_level1, runs=2, duration=2.0)
    with pytest.raises(SpecError, match="another spec.*duration: folder 1.0, requested 2.0"):
        CampaignStore(tmp_path / "c", other)
    with pytest.raises(SpecError, match="base_seed"):
        CampaignStore(tmp_path / "c", _spec(bundle_level1, duration=SHORT, base_seed=3))
    # a record that belongs to another campaign is refused, not mixed in
    bad = tmp_path / "c" / "A" / "00000.json"
    bad.parent.mkdir()
    bad.write_text(
        json.dumps(
            {
                "schema": "montecarlo/1",
                "spec_hash": "0" * 16,
                "scenario": "A",
                "index": 0,
                "result": {},
            }
        )
    )
    with pytest.raises(SpecError, match="does not belong to this campaign"):
        CampaignStore(tmp_path / "c", spec).load("A", 0)
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "x.txt").write_text("x")
    with pytest.raises(SpecError, match="no spec.json"):
        CampaignStore(tmp_path / "junk", spec)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"runs": 0}, "runs"),
        ({"scenarios": ("A", "C")}, "scenarios"),
        ({"scenarios": ()}, "scenarios"),
        ({"duration": 0.033}, "duration"),
        ({"vertex_fraction": 1.5}, "vertex_fraction"),
        ({"base_seed": -1}, "base_seed"),
    ],
)
def test_an_invalid_spec_names_the_field(bundle_level1, kw, field):
    with pytest.raises(SpecError, match=field):
        _spec(bundle_level1, **kw)


@pytest.mark.parametrize(
    "args, field",
    [
        (["--runs", "0"], "--runs"),
        (["--runs", "many"], "--runs"),
        (["--scenarios", "A,C"], "--scenarios"),
        (["--scenarios", "A,A"], "--scenarios"),
        (["--workers", "-1"], "--workers"),
        (["--scheduler", "localhost"], "--scheduler"),
        (["--vertex-fraction", "2"], "--vertex-fraction"),
        (["--duration", "-4"], "--duration"),
    ],
)
def test_bad_arguments_are_named(tmp_path, capsys, args, field):
    with pytest.raises(SystemExit) as exc:
        cli.main(["montecarlo", "--out", str(tmp_path), *args])
    assert exc.value.code == 2
    assert f"argument {field}" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--bundle", "nowhere.npz"], "bundle not found: nowhere.npz"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers and --scheduler"),
        (["--duration", "0.033"], "duration must be a positive multiple of 0.05 s"),
    ],
)
def test_bad_input_fails_with_a_message(tmp_path, capsys, bundle_file, args, message):
    full = ["montecarlo", "--out", str(tmp_path), "--bundle", str(bundle_file), *args]
    assert cli.main(full) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "montecarlo.json").exists()


def test_an_unreachable_scheduler_is_named(tmp_path, capsys, bundle_file, monkeypatch):
    monkeypatch.setattr(dask_cluster, "CONNECT_TIMEOUT", "1s")
    args = [
        "montecarlo",
        "--out",
        str(tmp_path),
        "--bundle",
        str(bundle_file),
        "--runs",
        "1",
        "--scheduler",
        "tcp://127.0.0.1:9",
    ]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:9: could not connect to a dask scheduler" in err


def test_bad_input_from_the_shell_has_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "offline.cli",
            "montecarlo",
            "--bundle",
            str(tmp_path / "x.npz"),
            "--out",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert "bundle not found" in proc.stderr and "Traceback" not in proc.stderr


def test_a_small_campaign_keeps_the_guarantee(tmp_path, bundle_level1, bundle_file):
    """Both scenarios, uniform and vertex draws: no violation of the original
    constraints and every row's observed error below its bound, through the command."""
    out = tmp_path / "out"
    argv = ["montecarlo", "--bundle", str(bundle_file), "--out", str(out), "--runs", "2"]
    argv += ["--duration", "5", "--vertex-fraction", "0.5", "--workers", "0"]
    code = cli.main(argv)
    summary = json.loads((out / "montecarlo.json").read_text())
    assert code == 0, summary
    assert summary["runs"] == 4 and summary["errors"] == 0
    assert summary["violations"] == 0
    assert summary["draws"] == {"uniform": 2, "vertices": 2}
    ratios = summary["max_observed_over_bound"]
    assert set(ratios) == set(NAMES)
    # the disturbances and noise do show in the errors, and stay inside the bounds
    assert all(0.0 < r < 1.0 for r in ratios.values()), ratios
    for row in summary["rows"]:
        assert row["max_observed"] == pytest.approx(row["max_observed_over_bound"] * row["bound"])
        assert row["min_margin"] > 0.0
    assert set(summary["per_scenario"]) == {"A", "B"}
    assert summary["guarantee_holds"] is True
    assert (summary["failures"], summary["waveoffs"], summary["first_qp_infeasible"]) == (0, 0, 0)
    # the bounds hold at every substep, so the ratio checked is the one over every substep
    at_samples = summary["max_observed_over_bound_at_samples"]
    assert all(at_samples[k] <= ratios[k] for k in NAMES)
    assert summary["max_observed_over_bound_all_substeps"] == ratios
    # the proof beside the samples, and what zero failures in 4 runs prove: little
    assert summary["handover"]["holds"] is True
    conf = summary["per_scenario"]["B"]["confidence"]
    assert conf["failures"] == 0 and conf["runs"] == 2
    assert conf["failure_probability_upper"] == pytest.approx(1.0 - 0.05**0.5)
    assert "machine" in summary["meta"] and summary["meta"]["date"].startswith("20")
    assert (out / "montecarlo_margins.png").stat().st_size > 10_000
    md = (out / "montecarlo.md").read_text()
    assert "| \\|dT_c\\| |" in md and "holds" in md
    # the same command again reuses every run
    assert cli.main(argv) == 0
    again = json.loads((out / "montecarlo.json").read_text())
    assert again["meta"]["executed"] == 0 and again["meta"]["reused"] == 4
    assert again["rows"] == summary["rows"]


def test_a_run_whose_first_qp_is_infeasible_is_counted_not_hidden(bundle_level1):
    rec = run_one(
        bundle_level1, "A", 0, base_seed=0, vertex_fraction=0.0, duration=SHORT, spec_hash="x" * 16
    )
    failed = {
        **rec,
        "index": 1,
        "result": {
            "seed": 1,
            "draws": "vertices",
            "error": "RuntimeError: simulate: planner.solve failed at substep 5000 (primal "
            "infeasible); no earlier ok plan to shift",
        },
    }
    summary = aggregate([rec, failed], bundle_level1)
    assert (summary["runs"], summary["flown"], summary["errors"]) == (2, 1, 1)
    assert summary["first_qp_infeasible"] == 1 and summary["all_runs_flown"] is False
    # the ratios cover the run flown; the one that was not is a failure, and named
    assert summary["guarantee_holds"] is False and summary["failures"] == 1
    assert summary["failed_runs"][0]["why"] == ["first_qp_infeasible"]
    md = markdown(
        summary,
        {
            "duration": SHORT,
            "vertex_fraction": 0.0,
            "base_seed": 0,
            "campaign_hash": "x",
            "executed": 2,
            "reused": 0,
            "workers": 0,
            "scheduler": None,
            "wall_seconds": 1.0,
        },
    )
    assert "first QP infeasible at t = 0" in md and "A 1 (vertices)" in md
    assert "DOES NOT HOLD" in md


@pytest.mark.parametrize(
    ("runs", "failures", "upper"), [(1108, 0, 1.0 - 0.05 ** (1 / 1108)), (10, 10, 1.0)]
)
def test_confidence_bounds_the_failure_probability_like_clopper_pearson(runs, failures, upper):
    conf = confidence(runs, failures)
    assert conf["failure_probability_upper"] == pytest.approx(upper, rel=1e-9)
    if runs == 1108:  # the 3-sigma statement of the guarantee issue: 99.73 %
        assert round(100.0 * conf["success_probability_lower"], 2) == 99.73
        assert "1 - 0.05^(1/1108)" in conf["statement"]
    # one failure in 1108: the exact binomial tail at the bound is 5 % (Clopper-Pearson)
    from scipy.stats import binom

    one = confidence(1108, 1)["failure_probability_upper"]
    assert binom.cdf(1, 1108, one) == pytest.approx(0.05, rel=1e-6)
