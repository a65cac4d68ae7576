"""``python -m bench.cfd_build --model wing3d``: the wing's stage ladder per level, each
level in its own process, the result file with the machine, and its argument errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from bench.cfd_build import WING_STAGES, WING_THROUGH, one_wing_level
from offline.cfd3d.mesh import MAX_LEVEL, Mesh3DSpec, build_mesh3d
from rompc_core.euler.residual3d import EulerResidual3D, FlowCondition


def test_the_wing_ladder_stops_where_it_is_told_and_counts_the_jacobian():
    row = one_wing_level(0, "jacobian")
    assert list(row["seconds"]) == ["mesh", "residual", "jacobian"]
    assert row["cells"] == 256 and row["n_cfd"] == 1280
    mesh = build_mesh3d(Mesh3DSpec(level=0))
    problem = EulerResidual3D(
        mesh=mesh.geometry(), flow=FlowCondition(mach=0.09, alpha=0.0), centre=np.zeros(2)
    )
    assert row["jacobian_nnz"] == problem.state_jacobian(problem.freestream_state()).nnz
    assert "build" not in row["seconds"] and "alpha0_deg" not in row
    assert row["peak_rss_mb"] > 0.0
    assert list(one_wing_level(0, "mesh")["seconds"]) == ["mesh"]
    assert set(WING_THROUGH) == set(range(MAX_LEVEL + 1))
    assert set(WING_THROUGH.values()) <= set(WING_STAGES)


def test_the_wing_bench_writes_its_rows_with_the_machine(tmp_path):
    out = tmp_path / "cfd_wing.json"
    proc = subprocess.run(
        [sys.executable, "-m", "bench.cfd_build", "--model", "wing3d", "--levels", "0",
         "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    assert result["model"] == "wing3d" and "date" in result["machine"]
    (row,) = result["levels"]
    assert row["level"] == 0 and row["through"] == "build"
    assert row["seconds"]["build"] > 0.0 and abs(row["alpha0_deg"] - 1.965) < 0.01
    assert "| 0 | 256 | 1,280 |" in proc.stdout
    assert not (tmp_path / "cfd_wing.json.tmp").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--model", "wing3d", "--levels", "7"], "--levels"),
        (["--through", "jacobian"], "--through"),
        (["--model", "wing3d", "--through", "trim"], "--through"),
    ],
)
def test_bad_arguments_exit_2_naming_the_argument(args, message, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "bench.cfd_build", *args, "--out", str(tmp_path / "x.json")],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (tmp_path / "x.json").exists()
