"""The main job on the default model (slow: ~6 min from an empty cache; run with -m slow).

What issue 3 asks to be shown on the default model: A_eps stable on the full-size
error system, the Table 1 analogue, and scenario A converging with no constraint
violated, the nominal plans inside the tightened sets and the observed errors below
their bounds."""

import json
from pathlib import Path

import pytest

from offline.cli import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    cache = Path(__file__).resolve().parents[1] / ".cache" / "offline"
    assert main(["run", "--quick", "--out", str(out), "--cache", str(cache)]) == 0
    return json.loads((out / "report.json").read_text()), out


def test_error_system_is_stable_and_the_rom_has_26_states(report):
    r = report[0]["rom"]
    assert r["n_rom"] == 26
    assert r["a_eps_spectral_abscissa"] < -0.05


def test_table_1_analogue_tightens_every_row(report):
    rows = report[0]["tightening"]["rows"]
    assert [row["name"] for row in rows] == [
        "dp_x", "dp_z", "dtheta", "dp_x_dot", "dp_z_dot", "dtheta_dot", "dT_c", "dM_c"
    ]  # fmt: skip
    for row in rows:
        assert 0.0 < row["tightened"] < row["original"]
        assert row["difference"] == pytest.approx(row["original"] - row["tightened"])


@pytest.mark.parametrize("run", ["A", "A_disturbed", "B", "B_disturbed"])
def test_scenarios_converge_inside_the_constraints_and_the_bounds(report, run):
    s = report[0]["scenarios"][run]
    assert s["converged"], s
    assert not s["violated"], s["min_margin"]
    assert s["nominal_plan_max_violation_of_tightened"] <= 1e-7
    assert max(s["max_abs_error_over_bound"].values()) <= 1.0, s["max_abs_error_over_bound"]
    assert (report[1] / s["figure"]).stat().st_size > 0
