"""The main job's graph stage: run_graph.sh flies scenario A in lockstep, and the report
made from the MCAP recording matches the reference simulator."""

import os
import subprocess
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

ROOT = Path(__file__).resolve().parents[1]


def test_report_from_the_recording_matches_the_reference_simulator(bundle_level1, tmp_path):
    from offline.controller_bundle import save_controller_bundle
    from offline.reports.graph_report import graph_section

    b = bundle_level1
    bundle = tmp_path / "controller_bundle.npz"
    save_controller_bundle(bundle, b.arrays, b.meta, b.config)
    env = dict(os.environ, ROS_DOMAIN_ID=str(1 + (os.getpid() + 41) % 100))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    proc = subprocess.run(
        [
            "bash",
            str(ROOT / "scripts/run_graph.sh"),
            "--bundle",
            str(bundle),
            "--scenario",
            "A",
            "--duration",
            "3",
            "--out",
            str(tmp_path),
        ],
        check=False,
        capture_output=True,
        text=True,
        env=env,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    section, md, files = graph_section(tmp_path / "graph_A_lockstep", bundle, "A", 3.0, 0, "off")
    assert section["equivalence_max_abs_diff"] <= 1e-9
    assert section["messages"]["/ground_truth"] == 301
    # every command: see test_every_command_is_recorded (known defect, xfail)
    assert files["figure"].stat().st_size > 0
    assert "MCAP" in md


@pytest.mark.xfail(
    reason="known defect (issue 4): the plant gates lockstep on subscribers of its own "
    "topics only, so commands sent before the recorder has discovered the controller are "
    "lost (VOLATILE durability); seen under load: 189 of 301 recorded",
    strict=False,
)
def test_every_command_is_recorded(bundle_level1, tmp_path):
    test_report_from_the_recording_matches_the_reference_simulator(bundle_level1, tmp_path)
    from offline.reports.graph_report import read_recording

    rec = read_recording(tmp_path / "graph_A_lockstep")
    assert len(rec["/command"]) == 301
