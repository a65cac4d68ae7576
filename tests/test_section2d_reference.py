"""The section's reference figures beside the wing's (offline/reports/section2d_reference.py)
are those of the section's committed default job (tests/data/section2d_job_golden.json)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from offline.reports.section2d_reference import SECTION2D_DIFFERENCE, SECTION2D_TRIM

GOLDEN = Path(__file__).parent / "data" / "section2d_job_golden.json"


def test_the_reference_is_the_sections_committed_default_job():
    golden = json.loads(GOLDEN.read_text())["offline"]
    for key, value in SECTION2D_TRIM.items():
        assert value == pytest.approx(golden[key], rel=1e-5), key
    for name, value in SECTION2D_DIFFERENCE.items():
        assert value == pytest.approx(golden[f"{name}.difference"], rel=1e-5), name
