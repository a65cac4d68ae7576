"""Bad input to the main job: a clear error naming the parameter, non-zero exit, no report."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from offline import cli

ROOT = Path(__file__).resolve().parents[1]
SECTION = ("--set", "cfd.model=section2d")


def _run(tmp_path, *args):
    out = tmp_path / "out"
    out.mkdir(exist_ok=True)
    # a report from an earlier run must not survive a failed one
    (out / "report.json").write_text(json.dumps({"cfd": {"stale": True}}))
    code = cli.main(["run", "--out", str(out), "--no-cache", "--quick", *args])
    return code, out


@pytest.mark.parametrize(
    "args, field",
    [
        ([*SECTION, "--set", "uav.chord=0"], "uav.chord"),
        ([*SECTION, "--level", "0"], "mesh.level"),
        (["--level", "9"], "mesh3d.level"),  # the default model, the 3-D wing
        (["--set", "wing3d.cd0=-1"], "wing3d.cd0"),
        (["--set", "uav.chord=0"], "cfd.model=section2d"),  # the section's, not the wing's
        (["--set", "flight.v0=400"], "flight.v0"),
        ([*SECTION, "--set", "uav.mass=heavy"], "uav.mass"),
        ([*SECTION, "--set", "mesh.levl=2"], "mesh.levl"),
        (["--set", "mesh3d.levl=2"], "mesh3d.levl"),
        (["--set", "graph.mode=realtime"], "unknown section(s) graph"),
        (["--set", "scenario.name=B"], "unknown section(s) scenario"),
    ],
)
def test_invalid_parameter_is_named_and_leaves_no_report(tmp_path, capsys, args, field):
    code, out = _run(tmp_path, *args)
    assert code == 2
    assert field in capsys.readouterr().err
    assert not (out / "report.json").exists()
    assert not list(out.glob("*.part"))


def test_a_solve_that_does_not_converge_fails_cleanly(tmp_path, capsys):
    code, out = _run(tmp_path, *SECTION, "--level", "1", "--set", "steady.max_iter=2")
    assert code == 3
    err = capsys.readouterr().err
    assert "did not converge" in err and "steady.max_iter" in err
    assert not (out / "report.json").exists()
    assert not list(tmp_path.rglob("*.npz"))


def test_bad_input_exits_non_zero_from_the_shell(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "offline.cli",
            "run",
            "--out",
            str(tmp_path / "o"),
            "--no-cache",
            *SECTION,
            "--set",
            "uav.span=-1",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert "uav.span" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_an_unwritable_output_folder_exits_2_naming_it(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "out"
    assert cli.main(["run", "--out", str(out), "--no-cache", "--level", "1"]) == 2
    err = capsys.readouterr().err
    assert f"--out {out}: cannot write there" in err and "Traceback" not in err
