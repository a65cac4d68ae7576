"""The ``tightening`` section: the Table 1 analogue (paper V.B) as JSON and Markdown."""

from __future__ import annotations

import numpy as np

UNITS = {
    "dp_x": ("m", 1.0),
    "dp_z": ("m", 1.0),
    "dtheta": ("deg", float(np.degrees(1.0))),
    "dp_x_dot": ("m/s", 1.0),
    "dp_z_dot": ("m/s", 1.0),
    "dtheta_dot": ("deg/s", float(np.degrees(1.0))),
    "dT_c": ("N", 1.0),
    "dM_c": ("N m", 1.0),
}


def tightening_report(tightening: dict, terminal: dict | None = None) -> tuple[dict, str]:
    rows = tightening["rows"]
    section = {
        "rows": [
            {
                k: r[k]
                for k in ("name", "original", "tightened", "difference", "pct_from_disturbance")
            }
            | {
                "omega_part": r["omega_part"],
                "r_part": r["r_part"],
                "worst_substep": r["worst_substep"],
                "at": r["at"],
                # the bound at the MPC samples only (offset 0): what every substep costs
                "difference_at_samples": r["omega_part"] + r["r_part_per_substep"][0],
                "initial_term_per_unit_error": r["initial_term_per_unit_error"],
                "first_term": r["first_term"],
                "omega_tail": r["omega_tail"],
            }
            for r in rows
        ],
        "tau": tightening["tau"],
        "fluid_lags": tightening["fluid_lags"],
        "fluid_kernel_truncation": tightening["fluid_kernel_truncation"],
        "terminal_rows": tightening["terminal_rows"],
        "terminal_iterations": tightening["terminal_iterations"],
        "terminal_certificate_slack": tightening["terminal_certificate_slack"],
        "seconds": tightening["seconds"],
        "units": "SI (m, rad, m/s, rad/s, N, N m)",
    }

    def fmt(name: str, value: float) -> str:
        unit, scale = UNITS[name]
        return f"{value * scale:.3g} {unit}"

    def cell(r, key):
        return fmt(r["name"], r[key])

    head = "| | " + " | ".join(f"\\|{r['name']}\\|" for r in rows) + " |"
    every = all(r["at"] == "every substep" for r in rows)
    at_samples = [r["omega_part"] + r["r_part_per_substep"][0] for r in rows]
    cost = (
        [
            "| Bound at the MPC samples only | "
            + " | ".join(fmt(r["name"], v) for r, v in zip(rows, at_samples, strict=True))
            + " |",
            "| Cost of every substep | "
            + " | ".join(
                f"+{100.0 * (r['difference'] / v - 1.0):.0f}%"
                for r, v in zip(rows, at_samples, strict=True)
            )
            + " |",
        ]
        if every
        else []
    )
    lines = [
        "## Tightened constraints (Table 1 analogue)",
        "",
        (
            "Error bounds of DESIGN.md §5 for the implemented closed loop (backward-Euler "
            "plant, estimator and control law every 0.01 s, QP every 0.05 s), "
            + ("at every 0.01 s substep" if every else "at the MPC sample times only")
            + f"; tau = {tightening['tau']} MPC steps of 0.05 s; disturbance and "
            "noise boxes of paper V; positions relaxed to 500 m for the nominal sequences "
            "(docs/synthesis.md)."
        ),
        "",
        head,
        "|---" * (len(rows) + 1) + "|",
        "| Original constraint | " + " | ".join(cell(r, "original") for r in rows) + " |",
        "| Tightened constraint | " + " | ".join(cell(r, "tightened") for r in rows) + " |",
        "| Difference (error bound) | " + " | ".join(cell(r, "difference") for r in rows) + " |",
        "| % from disturbances | "
        + " | ".join(f"{r['pct_from_disturbance']:.0f}%" for r in rows)
        + " |",
        *cost,
        "",
        (
            f"Fluid kernel: {tightening['fluid_lags']} lags of 0.01 s (truncated at "
            f"{tightening['fluid_kernel_truncation']:.1e} of its peak). First term of §5 "
            "included: scenario B's pre-intercept flight, at most "
            f"{max(r['first_term'] / r['difference'] for r in rows):.1e} of a bound, and the "
            "disturbances and noise between tau and 2 tau lags, at most "
            f"{max(r['omega_tail'] / r['difference'] for r in rows):.1e}; not included: the "
            "free response of an error older than tau (flights longer than tau after their "
            "start), per unit initial error at most "
            f"{max(r['initial_term_per_unit_error'] for r in rows):.1e}. Terminal set: "
            f"{tightening['terminal_rows']} rows after {tightening['terminal_iterations']} "
            f"steps, invariance certificate slack {tightening['terminal_certificate_slack']:.1e}."
        ),
        "",
    ]
    return section, "\n".join(lines)
