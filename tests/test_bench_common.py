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


def test_loop_timeline_follows_each_substep_from_the_tick_to_the_command():
    from bench.loop_timeline import chains

    # two substeps: one plain chain, one with an MPC solve in it; a stray event before
    # the first tick and a tick whose command never came are not chains
    events = [
        ("status", 0.0, 0.001),
        ("plant tick", 1.000, 1.001),
        ("estimator applied", 1.0012, 1.0015),
        ("controller estimate", 1.0016, 1.0020),
        ("plant command", 1.0021, 1.0022),
        ("plant tick", 2.000, 2.001),
        ("estimator applied", 2.0011, 2.0014),
        ("mpc solve", 2.0015, 2.0025),
        ("controller estimate", 2.0026, 2.0030),
        ("plant command", 2.0032, 2.0033),
        ("plant tick", 3.000, 3.001),
    ]
    seen, spans, tick_to_command = chains(list(reversed(events)))  # any order in
    plain = ("plant tick", "estimator applied", "controller estimate", "plant command")
    assert seen == {plain: 1, (*plain[:2], "mpc solve", *plain[2:]): 1}
    assert tick_to_command == pytest.approx([0.0021, 0.0032])
    assert spans["plant tick -> estimator applied"] == pytest.approx([0.0002, 0.0001])
    assert spans["dur mpc solve"] == pytest.approx([0.001])
