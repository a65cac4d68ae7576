"""The 2-D section's default job as a reference beside the 3-D wing's (issue 14, item 5).

What ``./run.sh`` gives on the NACA 0012 section (mesh level 2, n_CFD 10,240, LQR gains,
bounds over the nominal's own box): the glideslope trim and the Table 1 analogue's error
bounds (SI).  Copies of ``tests/data/section2d_job_golden.json``; the golden test of the
section's job (``tests/test_section2d_reference.py``) fails when they drift apart, so a
change of the section's figures is a change here too.
"""

from __future__ import annotations

SECTION2D_TRIM = {
    "alpha0_deg": 2.19545,
    "theta0_deg": -1.30455,
    "thrust0_N": 122.306,
    "moment0_Nm": 5.40606,
    "lift_slope_per_rad": 6.93393,
}
SECTION2D_DIFFERENCE = {
    "dp_x": 4.88757,
    "dp_z": 2.79345,
    "dtheta": 0.0388961,
    "dp_x_dot": 1.84621,
    "dp_z_dot": 1.25440,
    "dtheta_dot": 0.0757920,
    "dT_c": 10.2656,
    "dM_c": 2.25495,
}
