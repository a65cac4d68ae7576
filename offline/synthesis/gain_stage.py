"""The gain stage: K and L as configured (``control.gain_design``), with the full-size
A_eps check of eq. (17) for the gains in use.

``lqr`` returns the ROM stage's LQR gains (paper V.B). ``optimised`` runs the search of
:mod:`offline.synthesis.gain_design` from them. Its result is cached as a bundle, keyed
by the fluid model's key, the whole synthesis configuration and the sources of the code
that produces it.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from offline.aero_model import AeroVehicleModel
from offline.artifacts import code_digest, config_hash
from offline.synthesis.error_system import assemble_error_system, error_system_eigenvalues
from offline.synthesis.gain_design import GainDesign, GainDesignError, WeightMap, optimise_gains
from offline.synthesis.gains import Gains
from offline.synthesis.rom_stage import ROMStage, estimator_gust_noise
from offline.synthesis.settings import SynthesisConfig
from rompc_core.bundle import Bundle, BundleError, load_bundle, save_bundle
from rompc_core.fluid_kernel import FluidKernel

log = logging.getLogger(__name__)

# the code that decides the optimised gains (a change in any of it is a new cache entry)
SOURCES = (
    "synthesis/gain_design.py",
    "synthesis/gain_stage.py",
    "synthesis/gains.py",
    "synthesis/tightening.py",
    "synthesis/banded_lp.py",
    "synthesis/settings.py",
    "synthesis/rom_stage.py",
    "synthesis/error_system.py",
    "reduction/*.py",
    "fom.py",
    "rom.py",
    "rompc_core:*.py",
)


@dataclass
class GainStage:
    gains: Gains  # the gains in use
    design: GainDesign | None  # the search's result (None for "lqr")
    a_eps_eigs: np.ndarray  # rightmost eigenvalues of the full-size A_eps with these gains
    cached: bool


def gain_key(model: AeroVehicleModel, config: SynthesisConfig) -> str:
    return config_hash("gains", code_digest(*SOURCES), model.key, config.as_dict())


def _load(path: Path) -> tuple[GainDesign, np.ndarray] | None:
    try:
        b = load_bundle(path, required=("K", "L", "theta", "bound", "bound_lqr", "a_eps_eigs"))
    except BundleError as exc:
        log.warning("gains: ignoring unusable cache file (%s)", exc)
        return None
    m = b.meta
    design = GainDesign(
        K=b["K"], L=b["L"], theta=b["theta"], bound=b["bound"], bound_lqr=b["bound_lqr"],
        objective=m["objective"], objective_lqr=m["objective_lqr"], history=m["history"],
        seconds=m["seconds"], model_evaluations=m["model_evaluations"],
        realisation_order=m["realisation_order"], realisation_error=m["realisation_error"],
    )  # fmt: skip
    return design, b["a_eps_eigs"]


def build_gain_stage(
    model: AeroVehicleModel,
    stage: ROMStage,
    config: SynthesisConfig,
    kernel: FluidKernel,
    cache: Path | None,
    progress=None,
) -> GainStage:
    """The gains of ``config.control.gain_design`` (module docstring)."""
    cs = config.control
    if cs.gain_design == "lqr":
        return GainStage(stage.gains, None, stage.a_eps_eigs, cached=False)
    key = gain_key(model, config)
    path = cache / f"gains-{key}.npz" if cache else None
    loaded = _load(path) if path is not None and path.is_file() else None
    if loaded is not None:
        log.info("gains: loaded cached optimised design %s", path)
        design, eigs = loaded
        return GainStage(_with(stage.gains, design), design, eigs, cached=True)
    cons, rom = config.constraints, stage.rom
    weights = WeightMap(
        rom, np.array(cs.q_rigid), cs.q_fluid, np.diag(cs.r_input),
        config.disturbance.box, config.noise.box,
        gust_noise=estimator_gust_noise(model, rom, cs),
    )  # fmt: skip
    log.info("gains: optimising K and L for the tightening (%d steps)", cs.gain_iterations)
    design = optimise_gains(
        weights, kernel, stage.gains.Ad, stage.gains.Bd,
        np.concatenate([cons.state, cons.input]), cons.state_burn_in, cons.input,
        np.concatenate([config.disturbance.box, config.noise.box]),
        cs.dt, cs.substeps, cs.tau,
        iterations=cs.gain_iterations, trust_radius=cs.gain_trust_radius,
        max_row_increase=cs.gain_max_row_increase, evaluations=cs.gain_evaluations,
        intersample=cs.intersample_bounds, lp_solver=cs.lp_solver, progress=progress,
    )  # fmt: skip
    err = assemble_error_system(stage.a, stage.b, stage.bw, stage.fom.C, rom, design.K, design.L)
    eigs = error_system_eigenvalues(err, model.fluid_order)
    abscissa = float(np.max(eigs.real))
    if abscissa >= 0.0:
        raise GainDesignError(
            f"the optimised gains leave the full-size A_eps unstable (abscissa {abscissa:.3g})"
        )
    log.info(
        "gains: objective %.4f (LQR %.4f), A_eps abscissa %.4f 1/s",
        design.objective, design.objective_lqr, abscissa,
    )  # fmt: skip
    if path is not None:
        meta = {
            k: getattr(design, k)
            for k in ("objective", "objective_lqr", "history", "seconds", "model_evaluations",
                      "realisation_order", "realisation_error")
        }  # fmt: skip
        arrays = {k: getattr(design, k) for k in ("K", "L", "theta", "bound", "bound_lqr")}
        save_bundle(Bundle(arrays={**arrays, "a_eps_eigs": eigs}, config={}, meta=meta), path)
    return GainStage(_with(stage.gains, design), design, eigs, cached=False)


def _with(gains: Gains, design: GainDesign) -> Gains:
    """The ROM stage's gains with the designed K and L (the MPC's weights unchanged)."""
    return dataclasses.replace(gains, K=design.K, L=design.L)
