"""The main job on the default model, the 3-D wing (issue 14), on its coarsest mesh
(level 0, n_CFD 1,280; about 2 min): every offline stage, the wing's own synthesis
defaults (the Hankel tail picks the order), the report beside the paper's and the 2-D
section's numbers, and the nonlinear aircraft's file for the plant."""

from __future__ import annotations

import json

import pytest

from offline.cli import main
from rompc_core.bundle import bundle_schema
from rompc_core.nonlinear_file import SCHEMA_3D


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    cache = tmp_path_factory.mktemp("cache")
    argv = ["run", "--quick", "--level", "0", "--out", str(out), "--cache", str(cache)]
    assert main(argv) == 0
    return json.loads((out / "report.json").read_text()), out


def test_the_default_job_builds_the_wing_with_its_own_defaults(report):
    r, out = report
    cfd, rom = r["cfd"], r["rom"]
    assert cfd["model"] == "wing3d" and cfd["mesh_level"] == 0 and cfd["n_cfd"] == 1280
    # issue 14's verification rows: the fluid subsystem is stable
    assert cfd["fluid_rightmost_eig_real"] < 0.0
    assert cfd["fluid_rightmost_eig_real"] == max(re for re, _ in cfd["fluid_rightmost_eigs"])
    # the tail criterion (rom.order 0 on the wing) sets the order: tail below rom.tail_tol
    assert rom["hsv_tail_ratio"] <= 1e-3
    assert rom["n_rom_fluid"] != 20 and rom["n_rom"] == rom["n_rom_fluid"] + 6
    assert rom["fom_unstable"] is True  # the paper's aircraft's FOM is unstable too
    assert rom["a_eps_spectral_abscissa"] < -0.05
    assert bundle_schema(out / "nonlinear_aircraft.npz") == SCHEMA_3D


def test_the_report_puts_the_wing_beside_the_paper_and_the_section(report):
    r, out = report
    cfd = r["cfd"]
    for key in ("theta0_deg", "thrust0_N", "moment0_Nm"):  # the paper gives no alpha0
        assert key in cfd and key in cfd["trim_paper"] and key in cfd["trim_section2d"]
    tight = r["tightening"]
    names = [row["name"] for row in tight["rows"]]
    assert [row["name"] for row in tight["rows_paper"]] == names
    assert [row["name"] for row in tight["rows_section2d"]] == names
    md = (out / "report.md").read_text()
    assert "| trim | this model | paper | 2-D section (level 2) |" in md
    for name in ("wing3d_mesh.png", "wing3d_cp.png", "wing3d_span_loading.png"):
        assert (out / name).stat().st_size > 10_000, name


def test_table_1_tightens_every_row_and_the_scenarios_fly_inside(report):
    r, _ = report
    for row in r["tightening"]["rows"]:
        assert 0.0 < row["tightened"] < row["original"], row["name"]
    for run in ("A", "A_disturbed", "B", "B_disturbed"):
        s = r["scenarios"][run]
        assert s["converged"] and not s["violated"], run
