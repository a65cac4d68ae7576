"""bench.common.merge_bench_json: benches add their keys to one out/bench.json."""

import json

import pytest

from bench.common import machine, merge_bench_json


def test_merge_keeps_other_benches_keys(tmp_path):
    path = tmp_path / "bench.json"
    merge_bench_json(path, {"mpc_step_ms": {"median": 0.1}, "mpc_peers": {"osqp": {"median": 1}}})
    merge_bench_json(path, {"plant_step_ms": {"median": 0.02}, "mpc_step_ms": {"median": 0.2}})
    data = json.loads(path.read_text())
    assert data["mpc_step_ms"] == {"median": 0.2}
    assert data["plant_step_ms"] == {"median": 0.02}
    assert data["mpc_peers"] == {"osqp": {"median": 1}}
    assert not list(tmp_path.glob("*.tmp"))


def test_merge_refuses_a_corrupt_file(tmp_path):
    path = tmp_path / "bench.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        merge_bench_json(path, {"offline_seconds": 1.0})
    assert path.read_text() == "{not json"


def test_machine_reports_load_and_cpus():
    m = machine()
    assert m["cpu_count"] >= 1 and len(m["load_average"]) == 3
