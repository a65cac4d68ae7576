"""Core objects of the closed loop built from a controller bundle.

The reference simulator, the ROS nodes and the tests construct their plant,
estimator, nominal ROM, control law and MPC here, so they all run on the same
numbers (:mod:`rompc_core.controller_bundle`).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from rompc_core.control_law import ControlLaw
from rompc_core.controller_bundle import ControllerBundle
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.fluid_kernel import FluidKernel
from rompc_core.mpc import ROMPC, MPCData
from rompc_core.nominal import NominalROM
from rompc_core.plant import ConvolutionPlant
from rompc_core.scenarios import SCENARIO_B_LEAD, Scenario, scenario_a
from rompc_core.vehicle import N_RIGID

SCENARIO_NAMES = ("A", "B")


def mpc_data(b: ControllerBundle) -> MPCData:
    return MPCData(
        A=b.mpc_A,
        B=b.mpc_B,
        Q=b.Q,
        R=b.R,
        P=b.P,
        N=b.horizon,
        hx=b.hx,
        hx_rhs=b.hx_rhs,
        hu=b.hu,
        hu_rhs=b.hu_rhs,
        Gf=b.Gf,
        gf=b.gf,
        K_t=b.K_t,
        sub_A=b.mpc_sub_A,
        sub_B=b.mpc_sub_B,
    )


def plant_from_bundle(b: ControllerBundle) -> ConvolutionPlant:
    """The backward-Euler FOM plant at the substep, through the bundle's fluid kernel."""
    f = np.asarray(b.kernel_f)
    rows = np.flatnonzero(np.abs(f).sum(axis=(0, 2)) > 0.0)
    kernel = FluidKernel(
        sigma=b.kernel_sigma,
        e11=b.kernel_e11,
        hb1=b.kernel_hb1,
        hbw1=b.kernel_hbw1,
        f=f,
        truncation=float(b.meta.get("kernel_truncation", 0.0)),
        seconds=0.0,
        load_rows=rows,
    )
    plant = ConvolutionPlant(b.fom(), dt=b.h, kernel=kernel)
    x0 = np.asarray(b.scenario_b_x0)
    plant.register_free_response(x0[N_RIGID:], b.scenario_b_free)
    return plant


class LoopParts:
    """The closed loop's parts on the bundle's numbers, each built when first used: a node
    needs one or two of them, and the plant's kernel and the QP's condensing take time."""

    def __init__(self, b: ControllerBundle, **mpc_settings) -> None:
        self.bundle, self._mpc_settings = b, mpc_settings

    @cached_property
    def plant(self) -> ConvolutionPlant:
        return plant_from_bundle(self.bundle)

    @cached_property
    def estimator(self) -> ReducedOrderEstimator:
        b = self.bundle
        return ReducedOrderEstimator(b.rom_Ar, b.rom_Br, b.rom_Cr, b.L, dt=b.h)

    @cached_property
    def nominal(self) -> NominalROM:
        return NominalROM(self.bundle.rom_Ar, self.bundle.rom_Br, dt=self.bundle.h)

    @cached_property
    def law(self) -> ControlLaw:
        return ControlLaw(self.bundle.K)

    @cached_property
    def planner(self) -> ROMPC:
        return ROMPC(mpc_data(self.bundle), **self._mpc_settings)


def loop_parts(b: ControllerBundle, **mpc_settings) -> LoopParts:
    return LoopParts(b, **mpc_settings)


def scenario_from_bundle(b: ControllerBundle, name: str) -> Scenario:
    """Scenario ``"A"`` (paper V.C.1) or ``"B"`` (paper V.C.2, with the hand-over of
    :mod:`rompc_core.scenarios`) for the bundle's model."""
    n_rom, n_fom = b.rom_Ar.shape[0], b.fom_A.shape[0]
    if name == "A":
        return scenario_a(n_rom, n_fom)
    if name == "B":
        xbar0 = np.asarray(b.scenario_b_xbar0, dtype=float)
        return Scenario(
            name="B",
            xf0=np.asarray(b.scenario_b_x0),
            n_rom=n_rom,
            xhat0=xbar0.copy(),
            xbar0=xbar0.copy(),
            t_start=-SCENARIO_B_LEAD,
            ubar_pre=np.asarray(b.scenario_b_ubar),
        )
    raise ValueError(f"unknown scenario {name!r}; expected one of {', '.join(SCENARIO_NAMES)}")
