"""The main job on the 2-D section (about 4 min from an empty cache, in CI too).

What issue 3 asks to be shown on the section: A_eps stable on the full-size error
system, the Table 1 analogue, and scenario A converging with no constraint violated,
the nominal plans inside the tightened sets and the observed errors below their
bounds. And what issue 13 asks: the section's job does not change (it was the default
job until the 3-D wing became the default, issue 14). Its figures are compared with
``tests/data/section2d_job_golden.json`` (trim, reduction, Table 1, the closed-loop
margins), written from the report of the commit it names; a change that moves them
beyond round-off fails here until the file is rewritten on purpose::

    UAV_ROMPC_WRITE_GOLDEN=1 .venv/bin/python -m pytest tests/test_pipeline_section2d.py
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import OFFLINE_CACHE

from offline.cli import main

GOLDEN = Path(__file__).parent / "data" / "section2d_job_golden.json"
# the offline figures are deterministic sums: round-off; the closed-loop margins pass
# through 8,000 QP solves and an active-set decision each: round-off amplified
OFFLINE_RTOL, CLOSED_LOOP_RTOL = 1e-9, 1e-6
ROM_FIGURES = (
    "n_rom", "hsv_tail_ratio", "bt_error_bound", "bt_grid_error", "corrected_grid_error",
    "a_eps_spectral_abscissa",
)  # fmt: skip


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    cache = OFFLINE_CACHE  # shared with the cfd_section_level2 fixture (tests/conftest.py)
    argv = ["run", "--quick", "--set", "cfd.model=section2d", "--out", str(out)]
    assert main([*argv, "--cache", str(cache)]) == 0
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


def test_the_default_gains_are_lqr_and_the_table_sets_them_beside_the_paper(report):
    """The default design is LQR (the optimised one misses issue 17's targets on this
    model: docs/synthesis.md §7); the three-way table then has the paper's and LQR's."""
    t = report[0]["tightening"]
    assert t["gain_design"] == "lqr" and t["targets"] is None and t["design"] is None
    assert [r["difference"] for r in t["rows_lqr"]] == [r["difference"] for r in t["rows"]]
    total = sum(r["difference"] / r["original"] for r in t["rows"])
    assert t["sum_normalised_difference"] == pytest.approx(total, rel=1e-12)
    assert t["sum_normalised_difference_lqr"] == t["sum_normalised_difference"]
    assert t["sum_normalised_difference_paper"] == pytest.approx(2.876, abs=5e-4)
    assert t["a_eps_spectral_abscissa"] == report[0]["rom"]["a_eps_spectral_abscissa"]
    assert "### Error bounds by gain design" in (report[1] / "report.md").read_text()
    for key in ("A", "B"):  # settled inside the converged ball well before the end
        assert 0.0 < report[0]["scenarios"][key]["settling_time_s"] < 35.0


def golden_figures(r: dict) -> dict:
    """The figures of a report that define the default job's behaviour."""
    cfd, rom = r["cfd"], r["rom"]
    return {
        "offline": {
            **{k: cfd[k] for k in ("alpha0_deg", "theta0_deg", "thrust0_N", "moment0_Nm")},
            "lift_slope_per_rad": cfd["lift_slope_per_rad"],
            **{k: rom[k] for k in ROM_FIGURES},
            **{
                f"{row['name']}.{part}": row[part]
                for row in r["tightening"]["rows"]
                for part in ("difference", "omega_part", "r_part", "first_term")
            },
            "terminal_rows": r["tightening"]["terminal_rows"],
        },
        "closed_loop": {
            f"{run}.{kind}.{name}": value
            for run, s in r["scenarios"].items()
            for kind in ("min_margin", "max_abs_error_over_bound")
            for name, value in s[kind].items()
        },
    }


def test_the_default_job_gives_the_committed_figures(report):
    figures = golden_figures(report[0])
    if os.environ.get("UAV_ROMPC_WRITE_GOLDEN") == "1":
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
        ).stdout.strip()
        GOLDEN.write_text(json.dumps({"commit": commit, **figures}, indent=1) + "\n")
    golden = json.loads(GOLDEN.read_text())
    for part, rtol in (("offline", OFFLINE_RTOL), ("closed_loop", CLOSED_LOOP_RTOL)):
        assert sorted(figures[part]) == sorted(golden[part]), part
        got = np.array([figures[part][k] for k in sorted(golden[part])], dtype=float)
        want = np.array([golden[part][k] for k in sorted(golden[part])], dtype=float)
        np.testing.assert_allclose(got, want, rtol=rtol, atol=1e-12, err_msg=part)
