"""The controller bundle of a generic LTI plant (model interface (b)), and its loop.

One versioned ``.npz`` (:mod:`rompc_core.bundle`: a SHA-256 per array, atomic write)
with what the closed loop of a plant ``E x' = A x + B u + Bw w``, ``y = C x + D u + Dw
w`` needs, written by ``offline.lti`` and read here without any offline code:

* plant: ``fom_E, fom_A, fom_B, fom_Bw, fom_C, fom_D, fom_Dw``;
* ROM (the stage's coordinates): ``rom_A, rom_B, rom_C, rom_D``; gains ``K``, ``L``;
* QP (eq. 14): ``mpc_A, mpc_B, mpc_sub_A, mpc_sub_B, Q, R, P, K_t, hx, hx_rhs, hu,
  hu_rhs, Gf, gf``;
* the sets and bounds: ``constrained`` (output indices), ``z_box``, ``u_box``,
  ``z_tight``, ``u_tight``, ``error_bound``, ``d_box``, ``v_box``;
* the scenario: ``scenario_x0`` (plant), ``scenario_xbar0`` (estimate and nominal).

``meta``: ``dt, substeps, horizon, tau``, the names and ``model`` (file and SHA-256).
:func:`lti_loop_parts` builds the plant, estimator, nominal ROM, control law and MPC
from it, as :func:`rompc_core.assembly.loop_parts` does for the UAV.
"""

from __future__ import annotations

import os
from functools import cached_property
from typing import Any

import numpy as np

from rompc_core.bundle import SchemaBundle, load_schema_bundle, save_schema_bundle
from rompc_core.control_law import ControlLaw
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.mpc import ROMPC, MPCData
from rompc_core.nominal import NominalROM
from rompc_core.plant import BackwardEulerPlant
from rompc_core.scenarios import Scenario
from rompc_core.systems import DescriptorSystem

SCHEMA = "lti-controller/1"
FIELDS = (
    "fom_E", "fom_A", "fom_B", "fom_Bw", "fom_C", "fom_D", "fom_Dw",
    "rom_A", "rom_B", "rom_C", "rom_D", "K", "L",
    "mpc_A", "mpc_B", "mpc_sub_A", "mpc_sub_B", "Q", "R", "P", "K_t",
    "hx", "hx_rhs", "hu", "hu_rhs", "Gf", "gf",
    "constrained", "z_box", "u_box", "z_tight", "u_tight", "error_bound", "d_box", "v_box",
    "scenario_x0", "scenario_xbar0",
)  # fmt: skip
META = ("dt", "substeps", "horizon", "tau", "model", "input_names", "output_names")


class LTIControllerBundle(SchemaBundle):
    """A loaded, validated LTI controller bundle (module docstring)."""

    def fom(self) -> DescriptorSystem:
        a = self.arrays
        return DescriptorSystem(
            E=a["fom_E"], A=a["fom_A"], B=a["fom_B"], C=a["fom_C"], Bw=a["fom_Bw"],
            D=a["fom_D"], Dw=a["fom_Dw"],
            input_names=list(self.meta["input_names"]),
            output_names=list(self.meta["output_names"]),
        )  # fmt: skip


def save_lti_bundle(
    path: str | os.PathLike, arrays: dict[str, Any], meta: dict[str, Any], config: dict
) -> None:
    save_schema_bundle(
        path, arrays, meta, config, fields=FIELDS, meta_keys=META, schema=SCHEMA,
        what="lti bundle",
    )  # fmt: skip


def load_lti_bundle(
    path: str | os.PathLike, expected_config_hash: str | None = None
) -> LTIControllerBundle:
    """Load and validate; :class:`BundleError` names what is wrong."""
    b = load_schema_bundle(
        path, fields=FIELDS, meta_keys=META, schema=SCHEMA,
        expected_config_hash=expected_config_hash, missing_hint="build it with ./run.sh --spec",
    )  # fmt: skip
    return LTIControllerBundle.from_bundle(b)


class LTILoopParts:
    """The closed loop's parts on the bundle's numbers, each built when first used (the
    plant's sparse LU is the FOM's size; only the plant node and the simulator need it)."""

    def __init__(self, b: LTIControllerBundle, **mpc_settings) -> None:
        self.bundle, self._mpc_settings = b, mpc_settings

    @cached_property
    def plant(self) -> BackwardEulerPlant:
        return BackwardEulerPlant(self.bundle.fom(), self.bundle.h)

    @cached_property
    def estimator(self) -> ReducedOrderEstimator:
        a = self.bundle.arrays
        return ReducedOrderEstimator(
            a["rom_A"], a["rom_B"], a["rom_C"], a["L"], dt=self.bundle.h, dr=a["rom_D"]
        )

    @cached_property
    def nominal(self) -> NominalROM:
        return NominalROM(self.bundle.rom_A, self.bundle.rom_B, dt=self.bundle.h)

    @cached_property
    def law(self) -> ControlLaw:
        return ControlLaw(self.bundle.K)

    @cached_property
    def planner(self) -> ROMPC:
        b, a = self.bundle, self.bundle.arrays
        data = MPCData(
            A=a["mpc_A"], B=a["mpc_B"], Q=a["Q"], R=a["R"], P=a["P"], N=b.horizon,
            hx=a["hx"], hx_rhs=a["hx_rhs"], hu=a["hu"], hu_rhs=a["hu_rhs"], Gf=a["Gf"],
            gf=a["gf"], K_t=a["K_t"], sub_A=a["mpc_sub_A"], sub_B=a["mpc_sub_B"],
        )  # fmt: skip
        return ROMPC(data, **self._mpc_settings)


def lti_loop_parts(b: LTIControllerBundle, **mpc_settings) -> LTILoopParts:
    """The closed loop's parts on the bundle's numbers."""
    return LTILoopParts(b, **mpc_settings)


def lti_scenario(b: LTIControllerBundle) -> Scenario:
    """The bundle's scenario: the plant and the ROM at rest under the spec's input."""
    x0, xbar0 = np.asarray(b.scenario_x0), np.asarray(b.scenario_xbar0)
    return Scenario(
        name="steady_input", xf0=x0, n_rom=xbar0.size, xhat0=xbar0.copy(), xbar0=xbar0.copy()
    )
