"""The controller stage: fluid kernel, tightened constraints (Table 1), terminal
ingredients, the QP data, scenario data and the controller bundle the nodes load.

Cached as one bundle keyed by the fluid model's key and the whole synthesis
configuration: a second run with the same configuration loads it in a second.

The fluid kernel needs only the FOM, so the main job starts it before the ROM stage,
in a thread beside it (:func:`start_fluid_kernel`; SuperLU's solves release the GIL).
On the 3-D wing it is about 20 s of two threads (about 40 s of one core) that this
stage would otherwise wait for after the ROM stage (docs/benchmarks.md). The same
thread then computes the loads of scenario B's fluid state (a chain of one solve per
lag, 14 s on the wing), which also need only the FOM.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

from offline.aero_model import AeroVehicleModel
from offline.artifacts import code_digest, config_hash
from offline.fom import assemble_fom
from offline.progress import progress_bar
from offline.synthesis.gain_design import parameter_names
from offline.synthesis.gain_stage import build_gain_stage
from offline.synthesis.handover import steady_flight_first_term
from offline.synthesis.nominal_box import refine_tightening
from offline.synthesis.rom_stage import ROMStage
from offline.synthesis.settings import SynthesisConfig
from offline.synthesis.terminal_set import box_rows, terminal_ingredients
from offline.synthesis.tightening import tighten_constraints
from rompc_core.bundle import BundleError
from rompc_core.control_law import ControlLaw
from rompc_core.controller_bundle import (
    ControllerBundle,
    load_controller_bundle,
    save_controller_bundle,
)
from rompc_core.estimator import ReducedOrderEstimator
from rompc_core.fluid_kernel import FluidKernel, fluid_kernel
from rompc_core.nominal import NominalROM
from rompc_core.nonlinear_plant import fom_digest
from rompc_core.plant import ConvolutionPlant
from rompc_core.scenarios import (
    SCENARIO_B_LEAD,
    flight_from_meta,
    flight_steady_state,
    scenario_b,
)
from rompc_core.vehicle import INPUTS, N_RIGID, RIGID_STATES

log = logging.getLogger(__name__)

BUNDLE_NAME = "controller_bundle.npz"


# the code that decides the bundle's numbers (a change in any of it is a new bundle)
SOURCES = (
    "synthesis/*.py",
    "reduction/*.py",
    "fom.py",
    "rom.py",
    "rompc_core:*.py",
)


def synthesis_key(model: AeroVehicleModel, config: SynthesisConfig) -> str:
    return config_hash("controller", code_digest(*SOURCES), model.key, config.as_dict())


@dataclass
class ControllerStage:
    bundle: ControllerBundle
    tightening: dict  # the report rows and the numbers behind them
    seconds: dict
    cached: bool


def scenario_b_fluid_state(fom, meta: dict, order: np.ndarray) -> np.ndarray:
    """The fluid part of scenario B's initial FOM state (the FOM's steady state of the
    V = 35 m/s, gamma = -2 deg flight), as :func:`rompc_core.scenarios.scenario_b` sets it."""
    _, steady = flight_steady_state(fom, **flight_from_meta(meta), order=order)
    return steady.x[N_RIGID:]


class BackgroundKernel:
    """:func:`rompc_core.fluid_kernel.fluid_kernel` of a FOM, computed in a thread, and
    then, given the model's trim ``meta``, the loads of scenario B's fluid state
    (:meth:`FluidKernel.free_response` of :func:`scenario_b_fluid_state`).

    :meth:`result` waits for the kernel and checks that it is the kernel of the FOM the
    stage asks for (:func:`fom_digest`); :meth:`free_response` gives the loads only for
    the very fluid state they were computed from. Not a daemon thread: a job that fails
    before the controller stage waits for it at exit (at most the thread's time) and
    keeps its exit code (a daemon thread still running at interpreter shutdown can turn
    it into 120)."""

    def __init__(
        self, fom, h: float, order: np.ndarray, max_lags: int, meta: dict | None = None
    ) -> None:
        self.digest, self.h, self.max_lags = fom_digest(fom), float(h), int(max_lags)
        self._kernel: FluidKernel | None = None
        self._free: tuple[np.ndarray, np.ndarray] | None = None
        self._error: BaseException | None = None
        self._kernel_done = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(fom, order, meta), name="fluid-kernel"
        )
        self._thread.start()

    def _run(self, fom, order, meta) -> None:
        try:
            self._kernel = fluid_kernel(fom, self.h, order, max_lags=self.max_lags)
        except Exception as exc:  # noqa: BLE001 (re-raised by result() in the stage's thread)
            self._error = exc
            return
        finally:
            self._kernel_done.set()
        if meta is None:
            return
        try:
            w0 = scenario_b_fluid_state(fom, meta, order)
            self._free = (w0, self._kernel.free_response(w0, self._kernel.lags))
        except Exception as exc:  # noqa: BLE001 (the stage computes them itself: None)
            log.warning("controller: scenario B's loads in the background failed: %s", exc)

    def result(self, fom, h: float, max_lags: int) -> FluidKernel | None:
        """The kernel, if it is that of ``fom`` at ``(h, max_lags)`` (else None)."""
        if (fom_digest(fom), float(h), int(max_lags)) != (self.digest, self.h, self.max_lags):
            return None
        self._kernel_done.wait()
        if self._error is not None:
            raise self._error
        return self._kernel

    def free_response(self, kernel: FluidKernel, w0: np.ndarray) -> np.ndarray | None:
        """The loads of the fluid state ``w0`` under ``kernel``, if this job computed
        exactly those (waits for the thread); else None."""
        if kernel is not self._kernel:
            return None
        self._thread.join()
        if self._free is None or not np.array_equal(self._free[0], w0):
            return None
        return self._free[1]


def start_fluid_kernel(
    model: AeroVehicleModel, config: SynthesisConfig, cache: Path | None
) -> BackgroundKernel | None:
    """Start the fluid kernel of the controller stage now, in a thread (module docstring),
    unless the stage's bundle is cached and will not need it."""
    path = cache / f"controller-{synthesis_key(model, config)}.npz" if cache else None
    if path is not None and path.is_file():
        return None
    cs = config.control
    log.info("controller: fluid kernel started in the background")
    return BackgroundKernel(
        assemble_fom(model.aero),
        cs.substep,
        model.fluid_order,
        cs.substeps * cs.tau,
        meta=model.aero.meta,
    )


def _scenario_b(
    model: AeroVehicleModel,
    stage: ROMStage,
    kernel: FluidKernel,
    kernel_job: BackgroundKernel | None = None,
):
    """Scenario B (paper V.C.2): the FOM's and the ROM's steady states of the
    V = 35 m/s, gamma = -2 deg flight, and the loads of the FOM's fluid state (from
    ``kernel_job`` if it computed them for this state)."""
    sc = scenario_b(
        stage.fom,
        stage.rom.Ar,
        stage.rom.Br,
        **flight_from_meta(model.aero.meta),
        lead=SCENARIO_B_LEAD,
        order=model.fluid_order,
    )
    w0 = sc.xf0[N_RIGID:]
    free = None if kernel_job is None else kernel_job.free_response(kernel, w0)
    if free is None:
        free = kernel.free_response(w0, kernel.lags)
    return sc, free


def build_controller_stage(
    model: AeroVehicleModel,
    stage: ROMStage,
    config: SynthesisConfig,
    cache: Path | None,
    out_bundle: Path | None = None,
    kernel_job: BackgroundKernel | None = None,
) -> ControllerStage:
    """Everything after the ROM; writes the bundle to ``out_bundle`` (and the cache).
    ``kernel_job``: the fluid kernel started by :func:`start_fluid_kernel` (used if it
    is this stage's: the same FOM, substep and lags)."""
    key = synthesis_key(model, config)
    path = cache / f"controller-{key}.npz" if cache else None
    if path is not None and path.is_file():
        try:
            b = load_controller_bundle(path)
            log.info("controller: loaded cached bundle %s", path)
            if out_bundle is not None:
                _copy(path, out_bundle)
            return ControllerStage(b, b.meta["tightening"], b.meta["seconds"], cached=True)
        except BundleError as exc:
            log.warning("controller: ignoring unusable cache file (%s)", exc)
    seconds: dict[str, float] = {}
    cs, cons = config.control, config.constraints
    h = cs.substep
    rom = stage.rom
    n, m = rom.Br.shape

    t0 = time.perf_counter()
    max_lags = cs.substeps * cs.tau
    kernel = None if kernel_job is None else kernel_job.result(stage.fom, h, max_lags)
    if kernel is None:
        log.info("controller: fluid kernel of the backward-Euler FOM at h = %g s", h)
        kernel = fluid_kernel(stage.fom, h, model.fluid_order, max_lags=max_lags)
    seconds["fluid_kernel"] = time.perf_counter() - t0  # the wait, if started earlier
    seconds["fluid_kernel_compute"] = kernel.seconds

    t0 = time.perf_counter()
    gstage = build_gain_stage(
        model, stage, config, kernel, cache, progress=progress_bar("gain design", "step")
    )
    g = gstage.gains
    seconds["gain_design"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    sc_b, free_b = _scenario_b(model, stage, kernel, kernel_job)
    # the first term of the error bounds for windows that start on B's pre-intercept flight
    plant_b = ConvolutionPlant(stage.fom, dt=h, kernel=kernel)
    plant_b.register_free_response(sc_b.xf0[N_RIGID:], free_b)  # computed once
    first_b = steady_flight_first_term(
        plant_b,
        ReducedOrderEstimator(rom.Ar, rom.Br, rom.Cr, g.L, dt=h),
        NominalROM(rom.Ar, rom.Br, dt=h),
        ControlLaw(g.K),
        sc_b.xf0,
        sc_b.xbar0,
        cs.tau,
        cs.substeps,
    )
    seconds["scenario_b"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    n_lps = 8 * (cs.substeps if cs.intersample_bounds else 1)
    log.info("controller: error bounds (tau = %d, %d LPs)", cs.tau, n_lps)
    tight = tighten_constraints(
        stage.fom,
        model.fluid_order,
        rom.Ar,
        rom.Br,
        rom.Cr,
        g.K,
        g.L,
        g.Ad,
        g.Bd,
        cons.state,
        cons.state_burn_in,
        cons.input,
        config.disturbance.box,
        config.noise.box,
        cs.dt,
        cs.substeps,
        cs.tau,
        kernel=kernel,
        intersample=cs.intersample_bounds,
        first_term=np.abs(first_b).max(axis=1),
        lp_solver=cs.lp_solver,
        progress=progress_bar("error-bound LPs", "LP"),
        refine=partial(
            refine_tightening,
            ad=g.Ad,
            bd=g.Bd,
            relaxed=np.concatenate([cons.state_burn_in > cons.state, np.zeros(m, dtype=bool)]),
            rounds=cs.nominal_box_rounds,
        ),
    )
    seconds["tightening"] = time.perf_counter() - t0
    z_tight, u_tight = tight.tightened[:N_RIGID], tight.tightened[N_RIGID:]

    t0 = time.perf_counter()
    hx, hx_rhs = box_rows(z_tight, n)
    hu, hu_rhs = box_rows(u_tight, m)
    # the nominal between MPC samples: the QP and X_f keep it in the tightened set too
    sub_a, sub_b = NominalROM(rom.Ar, rom.Br, dt=h).intersample_maps(cs.substeps)
    log.info("controller: terminal set")
    fluid_rows, fluid_rhs = box_rows(tight.fluid_box, n, offset=N_RIGID)
    term = terminal_ingredients(
        g.Ad, g.Bd, g.Q, g.R, hx, hx_rhs, hu, hu_rhs, sub=(sub_a, sub_b),
        x_rows=(fluid_rows, fluid_rhs),
    )  # fmt: skip
    seconds["terminal_set"] = time.perf_counter() - t0

    rows = [
        {
            "name": name,
            "original": float(tight.original[i]),
            "tightened": float(tight.tightened[i]),
            "difference": float(tight.difference[i]),
            "omega_part": float(tight.omega_part[i]),
            "r_part": float(tight.r_part[i]),
            "r_part_per_substep": [float(v) for v in tight.r_part_per_offset[i]],
            "at": "every substep" if cs.intersample_bounds else "MPC sample times",
            "pct_from_disturbance": float(tight.pct_from_disturbance[i]),
            "worst_substep": int(tight.worst_offset[i]),
            "initial_term_per_unit_error": float(tight.initial_term[i]),
            "first_term": float(tight.first_term[i]),
            "omega_tail": float(tight.omega_tail[i]),
            # the nominal's own box (offline.synthesis.nominal_box): what the bounds over
            # the original boxes gave, and the room the certified tightening leaves over
            "tightened_over_original_boxes": float(
                tight.tightened[i]
                if tight.tightened_over_original is None
                else tight.tightened_over_original[i]
            ),
            "slack": float(0.0 if tight.slack is None else tight.slack[i]),
            "nominal_box": float(tight.r_box[i]),
        }
        for i, name in enumerate(tight.names)
    ]
    tightening = {
        "rows": rows,
        "gain_design": cs.gain_design,
        "a_eps_spectral_abscissa": float(np.max(gstage.a_eps_eigs.real)),
        "design": _design_summary(gstage, tight.names),
        "tau": cs.tau,
        "nominal_box_rounds": cs.nominal_box_rounds,
        "fluid_lags": tight.fluid_lags,
        "fluid_kernel_truncation": tight.fluid_truncation,
        "terminal_rows": int(term.terminal_set.G.shape[0]),
        "terminal_iterations": int(term.terminal_set.iterations),
        "terminal_certificate_slack": float(term.certificate_slack),
        "seconds": {**tight.seconds},
    }
    arrays = {
        "fom_E": stage.fom.E,
        "fom_A": stage.fom.A,
        "fom_B": stage.fom.B,
        "fom_Bw": stage.fom.Bw,
        "fom_C": stage.fom.C,
        "rom_Ar": rom.Ar,
        "rom_Br": rom.Br,
        "rom_Bdr": rom.Bdr,
        "rom_Cr": rom.Cr,
        "K": g.K,
        "L": g.L,
        "mpc_A": g.Ad,
        "mpc_B": g.Bd,
        "mpc_sub_A": sub_a,
        "mpc_sub_B": sub_b,
        "Q": g.Q,
        "R": g.R,
        "P": term.P,
        "K_t": term.K_t,
        "hx": hx,
        "hx_rhs": hx_rhs,
        "hu": hu,
        "hu_rhs": hu_rhs,
        "Gf": term.terminal_set.G,
        "gf": term.terminal_set.g,
        "z_box": cons.state,
        "u_box": cons.input,
        "z_tight": z_tight,
        "u_tight": u_tight,
        "error_bound": tight.difference,
        "d_box": config.disturbance.box,
        "v_box": config.noise.box,
        "scenario_b_x0": sc_b.xf0,
        "scenario_b_u": np.asarray(sc_b.info["u_B"]),
        "scenario_b_free": free_b,
        "scenario_b_xbar0": sc_b.xbar0,
        "scenario_b_ubar": sc_b.ubar_pre,
        "V_cfd": rom.V_cfd,
        "T_cfd": rom.T_cfd,
        "kernel_f": kernel.f,
        "kernel_sigma": kernel.sigma,
        "kernel_e11": kernel.e11,
        "kernel_hb1": kernel.hb1,
        "kernel_hbw1": kernel.hbw1,
    }
    meta = {
        "dt": cs.dt,
        "substeps": cs.substeps,
        "horizon": cs.horizon,
        "tau": cs.tau,
        "model": model.provenance,
        "trim": {k: v for k, v in model.aero.meta.items() if isinstance(v, (int, float, str))},
        "state_names": list(RIGID_STATES) + [f"fluid_{i}" for i in range(rom.n_fluid)],
        "input_names": list(INPUTS),
        "tightening": tightening,
        "seconds": seconds,
        "kernel_truncation": kernel.truncation,
        # (head states, inputs): the nominal box the error bounds hold over (positions at
        # their burn-in relaxation); scenario B's pre-intercept nominal must stay in it
        "r_part_box": [float(v) for v in tight.r_box],
    }
    cfg = {**model.config, "synthesis": config.as_dict()}
    target = path or out_bundle
    if target is None:
        raise ValueError("build_controller_stage needs a cache folder or an output path")
    save_controller_bundle(target, arrays, meta, cfg)
    if out_bundle is not None and target != out_bundle:
        _copy(target, out_bundle)
    b = load_controller_bundle(target)
    return ControllerStage(b, tightening, seconds, cached=False)


def _design_summary(gstage, names) -> dict | None:
    """The optimised design's figures for the report (None for LQR gains)."""
    d = gstage.design
    if d is None:
        return None
    return {
        "objective": d.objective,
        "objective_lqr": d.objective_lqr,
        "bound_without_first_term": dict(zip(names, map(float, d.bound), strict=True)),
        "bound_lqr_without_first_term": dict(zip(names, map(float, d.bound_lqr), strict=True)),
        "theta": dict(zip(parameter_names(), map(float, d.theta), strict=True)),
        "history": d.history,
        "seconds": d.seconds,
        "model_evaluations": d.model_evaluations,
        "kernel_realisation_order": d.realisation_order,
        "kernel_realisation_error": d.realisation_error,
        "cached": gstage.cached,
    }


def _copy(src: Path, dest: Path) -> None:
    from rompc_core.files import atomic_path

    with atomic_path(dest, suffix=".npz") as tmp:
        tmp.write_bytes(Path(src).read_bytes())
