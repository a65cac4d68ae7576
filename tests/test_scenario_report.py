"""A scenario whose first QP is infeasible is reported, not raised (issue 14: the wing's
tube left scenario A no room and the main job stopped with a traceback)."""

import numpy as np

from offline.reports.scenario_report import RUNS, infeasible_runs, scenario_report
from rompc_core.controller_bundle import ControllerBundle, load_controller_bundle
from rompc_core.simulator import NO_PLAN_TO_SHIFT
from rompc_core.vehicle import RIGID_STATES

SHORT = 1.0  # s after the MPC takes over: enough for B to be flown and A to fail


def _narrowed(b: ControllerBundle, tmp_path, dp_x_bound: float) -> ControllerBundle:
    """``b`` with the tightened dp_x bound ``dp_x_bound`` (m): scenario A starts 10 m
    behind, so its first QP has no solution below 10 m; B's hand-over is at dp_x = 0."""
    from rompc_core.controller_bundle import save_controller_bundle

    arrays = dict(b.arrays)
    i, n = RIGID_STATES.index("dp_x"), len(RIGID_STATES)
    z_tight, rhs = (np.array(arrays[k], dtype=float) for k in ("z_tight", "hx_rhs"))
    z_tight[i] = rhs[i] = rhs[n + i] = dp_x_bound  # the QP's rows [S; -S] x <= [z; z]
    arrays["z_tight"], arrays["hx_rhs"] = z_tight, rhs
    path = tmp_path / "narrow.npz"
    save_controller_bundle(path, arrays, b.meta, b.config)
    return load_controller_bundle(path)


def test_an_infeasible_first_qp_is_a_row_of_the_report_and_the_other_runs_are_flown(
    bundle_level1, tmp_path
):
    b = _narrowed(bundle_level1, tmp_path, 5.0)
    section, md = scenario_report(b, tmp_path, seed=3, duration=SHORT)
    assert set(section) == {key for key, _ in RUNS}
    assert infeasible_runs(section) == ["A", "A_disturbed"]
    for key in ("A", "A_disturbed"):
        entry = section[key]
        assert entry["failed_step"] == 0 and NO_PLAN_TO_SHIFT in entry["failure"]
        assert entry["converged"] is False and entry["figure"] is None
        assert f"| {key} | NO: first QP" in md
    for key in ("B", "B_disturbed"):
        entry = section[key]
        assert entry["first_qp_feasible"] and entry["violated"] is False, entry
        assert (tmp_path / entry["figure"]).stat().st_size > 0
    assert "**A first QP is infeasible**" in md
    assert "![Scenario A](" not in md and "![Scenario B](" in md
