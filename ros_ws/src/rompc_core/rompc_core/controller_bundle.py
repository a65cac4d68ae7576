"""The controller bundle: the one artifact the nodes load (DESIGN.md §1-2).

Schema on top of :mod:`rompc_core.bundle` (versioned npz, SHA-256 per field, config
hash, atomic write).  Everything a node needs is precomputed here, so that the
nodes, the reference simulator and the tests use the very same numbers:

* plant: the descriptor FOM ``fom_E, fom_A, fom_B, fom_Bw, fom_C``;
* ROM and gains: ``rom_Ar, rom_Br, rom_Bdr, rom_Cr, K, L``;
* the MPC model ``mpc_A, mpc_B`` (ZOH at ``dt``, eq. 13) and the nominal between samples
  ``mpc_sub_A, mpc_sub_B`` (``s`` substeps of the nominal ROM, s = 1 .. substeps - 1,
  for the QP's rows between samples); the estimator and nominal ROM discretise
  ``rom_*`` at the substep themselves (exact ZOH, deterministic);
* the fluid kernel of the backward-Euler FOM at the substep (``kernel_f``,
  ``kernel_sigma``, ``kernel_e11``, ``kernel_hb1``, ``kernel_hbw1``;
  :mod:`rompc_core.fluid_kernel`), so the plant needs no sparse factorisation;
* the QP data of eq. (14): ``Q, R, P, K_t, hx, hx_rhs, hu, hu_rhs, Gf, gf``;
* the constraint boxes: ``z_box, u_box`` (original), ``z_tight, u_tight``
  (tightened), ``error_bound`` (8 rows), ``d_box, v_box``;
* scenario data: ``scenario_b_x0`` (FOM state of the V = 35 m/s, gamma = -2 deg
  equilibrium at t = -50 s), ``scenario_b_u`` (its trim command deviation),
  ``scenario_b_free`` (the loads of its fluid state, for the convolution plant), and
  the ROM's steady state of the same flight, ``scenario_b_xbar0`` at t = -50 s and
  ``scenario_b_ubar``, where the estimator and the nominal ROM start and what the
  nominal flies until the hand-over (:mod:`rompc_core.scenarios`);
* ``V_cfd, T_cfd``: the lift of reduced fluid states (for initialising and plots).

``meta`` holds ``dt, substeps, horizon, tau, trim``, the names and ``model`` (where the
fluid model came from: our CFD with its grid, or a file with its SHA-256), and
``r_part_box``: the half-widths (rigid states, positions relaxed; inputs) of the nominal
box the error bounds hold over.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from rompc_core.bundle import BundleError, SchemaBundle, load_schema_bundle, save_schema_bundle
from rompc_core.systems import DescriptorSystem

SCHEMA = "controller/4"  # 4: meta "r_part_box"; 3: meta "model" for "grid"; 2: B's hand-over
FIELDS = (
    "fom_E",
    "fom_A",
    "fom_B",
    "fom_Bw",
    "fom_C",
    "rom_Ar",
    "rom_Br",
    "rom_Bdr",
    "rom_Cr",
    "K",
    "L",
    "mpc_A",
    "mpc_B",
    "mpc_sub_A",
    "mpc_sub_B",
    "Q",
    "R",
    "P",
    "K_t",
    "hx",
    "hx_rhs",
    "hu",
    "hu_rhs",
    "Gf",
    "gf",
    "z_box",
    "u_box",
    "z_tight",
    "u_tight",
    "error_bound",
    "d_box",
    "v_box",
    "scenario_b_x0",
    "scenario_b_u",
    "scenario_b_free",
    "scenario_b_xbar0",
    "scenario_b_ubar",
    "V_cfd",
    "T_cfd",
    "kernel_f",
    "kernel_sigma",
    "kernel_e11",
    "kernel_hb1",
    "kernel_hbw1",
)
META = (
    "dt", "substeps", "horizon", "tau", "model", "trim", "state_names", "input_names",
    "r_part_box",
)  # fmt: skip


class ControllerBundle(SchemaBundle):
    """Loaded, validated controller bundle; fields as in the module docstring."""

    @property
    def trim(self) -> np.ndarray:
        """``[T_c0, M_c0]`` (N, N m): the trim command; the graph's commands are absolute,
        ``trim + u``."""
        trim = self.meta["trim"]
        return np.array([float(trim["thrust0_N"]), float(trim["moment0_Nm"])])

    def fom(self) -> DescriptorSystem:
        return DescriptorSystem(
            E=self.arrays["fom_E"],
            A=self.arrays["fom_A"],
            B=self.arrays["fom_B"],
            C=self.arrays["fom_C"],
            Bw=self.arrays["fom_Bw"],
        )


def save_controller_bundle(
    path: str | os.PathLike, arrays: dict[str, Any], meta: dict[str, Any], config: dict
) -> None:
    save_schema_bundle(
        path, arrays, meta, config, fields=FIELDS, meta_keys=META, schema=SCHEMA,
        what="controller bundle",
    )  # fmt: skip


def load_controller_bundle(
    path: str | os.PathLike, expected_config_hash: str | None = None
) -> ControllerBundle:
    """Load and validate; :class:`BundleError` names what is wrong."""
    b = load_schema_bundle(
        path, fields=FIELDS, meta_keys=META, schema=SCHEMA,
        expected_config_hash=expected_config_hash,
    )  # fmt: skip
    trim = b.meta["trim"]
    for key in ("thrust0_N", "moment0_Nm"):
        value = trim.get(key) if isinstance(trim, dict) else None
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise BundleError(f"{path}: meta trim.{key} must be a finite number, got {value!r}")
    return ControllerBundle.from_bundle(b)
