"""The ROM stage: FOM (eqs. 5-6), scaled balanced truncation with static correction,
coupled ROM (eqs. 7-8), gains K, L (paper V.B) and the full-size A_eps check (eq. 17).

**Scaling.**  Balanced truncation weighs all inputs and outputs in their own units.
The fluid subsystem's inputs are the rigid-body states (rad and m/s) and its outputs
the loads (N and N m), so unscaled BT spends its states on whatever is numerically
large.  We balance the scaled system ``B S_u``, ``S_y C`` with ``S_u`` = the constraint
box of the rigid-body states (each input in units of its bound) and ``S_y`` = the
rigid-body acceleration each load causes in units of the rate bound per second,
``diag(1/(m v_x), 1/(m v_z), 1/(J_y q))``.  The projection is then applied to the
unscaled system (scaling changes which subspace is kept, not the ROM's units), so
the Hankel singular values and the error bound are in these scaled units.

**Static correction** (:mod:`offline.reduction.static_correction`): the lift gets
the quasi-static response of the truncated fluid modes, so the ROM's aerodynamic
derivatives at zero frequency are the FOM's exactly.

The balanced truncation (~40 s on the default mesh) and the correction are cached as
a bundle keyed by the fluid model's key, the scaling and the reduction settings.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from offline.aero_model import AeroVehicleModel
from offline.artifacts import code_digest, config_hash
from offline.dask_cluster import ClusterSpec
from offline.fom import assemble_fom, fluid_subsystem, rightmost_eigenvalues, standard_form
from offline.progress import progress_bar
from offline.reduction import (
    balanced_truncation,
    hinf_error_on_grid,
    static_correction,
)
from offline.reduction.frequency_pod import SnapshotResult, frequency_pod
from offline.reduction.grid_response import grid_response
from offline.reduction.snapshot_cluster import dask_runner
from offline.rom import ReducedOrderModel, couple_rom
from offline.synthesis.error_system import (
    ErrorSystem,
    assemble_error_system,
    error_system_eigenvalues,
)
from offline.synthesis.gains import Gains, design_gains, gust_process_noise
from offline.synthesis.settings import ControlSettings, ROMSettings, SynthesisConfig
from rompc_core.bundle import Bundle, BundleError, load_bundle, save_bundle
from rompc_core.landing_scenario import SOUND_SPEED_SEA_LEVEL
from rompc_core.sparse_lu import OrderedLU
from rompc_core.systems import DescriptorSystem

log = logging.getLogger(__name__)

GRID_OMEGAS = np.logspace(-2, 4, 25)  # rad/s, frequency grid of the BT error check


def fluid_scales(model: AeroVehicleModel, config: SynthesisConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(S_u, S_y)`` of the module docstring."""
    z = config.constraints.state
    m, j = model.mass, model.inertia_y
    s_y = np.array([1.0 / (m * z[3]), 1.0 / (m * z[4]), 1.0 / (j * z[5])])
    return z, s_y


def scaled_fluid_subsystem(model: AeroVehicleModel, config: SynthesisConfig) -> DescriptorSystem:
    fs = fluid_subsystem(model.aero)
    s_u, s_y = fluid_scales(model, config)
    c = fs.C.toarray() if sp.issparse(fs.C) else np.asarray(fs.C)
    return DescriptorSystem(
        E=fs.E,
        A=fs.A,
        B=fs.B * s_u,
        C=s_y[:, None] * c,
        input_names=fs.input_names,
        output_names=fs.output_names,
    )


# the code that decides the reduction's numbers (a change in any of it is a new cache entry)
SOURCES = (
    "reduction/*.py",
    "synthesis/rom_stage.py",
    "rom.py",
    "fom.py",
    "rompc_core:systems.py",
    "rompc_core:vehicle.py",
    "rompc_core:sparse_lu.py",
    "rompc_core:bundle.py",
    "rompc_core:files.py",
)


def _snapshot_truncation(
    scaled: DescriptorSystem,
    rs: ROMSettings,
    cluster: ClusterSpec,
    cache: Path | None,
    key: str,
    info: dict,
) -> SnapshotResult:
    """``rom.method = "frequency_pod"``: the snapshots on ``cluster`` (serial with no
    workers), their blocks kept in the cache (``snapshots-<key>``: a rerun resumes)."""
    progress = progress_bar("frequency snapshots", "node")
    quadrature = rs.quadrature()
    if cluster.workers == 0 and cluster.scheduler is None:
        res = frequency_pod(scaled, rs.order or None, rs.tail_tol, quadrature, progress=progress)
        info.update(
            snapshot_nodes=res.n_factorizations, snapshot_workers=0, **_quadrature_info(res)
        )
        return res
    if cache is None and cluster.scheduler is not None:
        raise ValueError(
            "rom.method=frequency_pod with --scheduler needs the cache folder (the workers "
            "read the operators and write their blocks there): drop --no-cache"
        )
    with tempfile.TemporaryDirectory() as scratch:
        folder = cache / f"snapshots-{key}" if cache else Path(scratch)
        stats: dict = {}
        with dask_runner(scaled, folder, cluster.workers, cluster.scheduler, stats) as runner:
            res = frequency_pod(
                scaled, rs.order or None, rs.tail_tol, quadrature, runner=runner, progress=progress
            )
        shutil.rmtree(folder, ignore_errors=True)  # done: the result is cached, not the blocks
    info.update(
        snapshot_nodes=res.n_factorizations,
        snapshot_workers=stats.get("workers", 0),
        snapshot_reused=stats.get("reused", 0),
        snapshot_scheduler=cluster.scheduler or "LocalCluster",
        **_quadrature_info(res),
    )
    return res


def _quadrature_info(res: SnapshotResult) -> dict:
    """What the adaptive quadrature did (``offline.reduction.frequency_pod``); a warning
    when the node budget stopped it."""
    if not res.converged:
        log.warning(
            "rom: the frequency quadrature stopped after %d LUs (rom.snapshot_max_nodes) "
            "before meeting rom.snapshot_tol (estimated error %.1e): raise one or the other",
            res.n_factorizations,
            res.quadrature_error,
        )
    return {
        "snapshot_panels": res.panels,
        "snapshot_rounds": res.rounds,
        "snapshot_quadrature_error": res.quadrature_error,
        "snapshot_hsv_nested_difference": res.hsv_nested_difference,
        "snapshot_converged": res.converged,
    }


def _static_correction(
    model: AeroVehicleModel, scaled: DescriptorSystem, bt, rs: ROMSettings
) -> np.ndarray | None:
    """The static correction of the scaled system (None: a plain projection)."""
    if not rs.static_correction:
        return None
    lu = OrderedLU(scaled.A, model.fluid_order)
    return static_correction(scaled, bt.V, bt.W, solve=lu.solve)


@contextlib.contextmanager
def _grid_response(
    scaled: DescriptorSystem, cluster: ClusterSpec, cache: Path | None, key: str, info: dict
) -> Iterator[Callable[[], np.ndarray]]:
    """:func:`grid_response` of the check grid; the operators in the cache folder, which a
    ``--scheduler``'s workers must see (``grid-<key>-<pid>``: not resumable, so one per
    job; removed afterwards)."""
    if cache is None and cluster.scheduler is not None:
        raise ValueError(
            "the ROM stage with --scheduler needs the cache folder (the workers read the "
            "operators there): drop --no-cache"
        )
    folder = cache / f"grid-{key}-{os.getpid()}" if cache is not None else None
    try:
        with grid_response(scaled, GRID_OMEGAS, cluster, folder, info) as response:
            yield response
    finally:
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)


def _reduce_fluid(
    model: AeroVehicleModel, config: SynthesisConfig, cache: Path | None, cluster: ClusterSpec
) -> dict:
    rs = config.rom
    s_u, s_y = fluid_scales(model, config)
    method = (
        (rs.method, rs.shift_reuse) if rs.method == "bt" else (rs.method, repr(rs.quadrature()))
    )
    key = config_hash(
        "bt-scaled",
        code_digest(*SOURCES),
        model.key,
        rs.order,
        rs.tail_tol,
        rs.static_correction,
        s_u.tolist(),
        s_y.tolist(),
        *method,
    )
    path = cache / f"bt-{key}.npz" if cache else None
    if path is not None and path.is_file():
        try:
            b = load_bundle(path, required=("V", "W", "T", "hsv"))
            log.info("rom: loaded cached balanced truncation %s", path)
            return {"V": b["V"], "W": b["W"], "T": b["T"], "hsv": b["hsv"], **b.meta}
        except BundleError as exc:
            log.warning("rom: ignoring unusable cache file (%s)", exc)
    scaled = scaled_fluid_subsystem(model, config)
    log.info("rom: %s of the scaled fluid subsystem (n = %d)", rs.method, scaled.n)
    snapshots: dict = {}
    if rs.method == "bt":
        # the check grid's LUs on the cluster while BT runs here (grid_response)
        with _grid_response(scaled, cluster, cache, key, snapshots) as full_response:
            bt = balanced_truncation(
                scaled, order=rs.order or None, tail_tol=rs.tail_tol, shift_reuse=rs.shift_reuse
            )
            t0 = time.perf_counter()
            t = _static_correction(model, scaled, bt, rs)
            response = full_response()  # one LU per point, used twice
    else:
        bt = _snapshot_truncation(scaled, rs, cluster, cache, key, snapshots)
        t0 = time.perf_counter()
        t = _static_correction(model, scaled, bt, rs)
        with _grid_response(scaled, cluster, cache, key, snapshots) as full_response:
            response = full_response()
    # T of the scaled system maps scaled inputs; in rigid-body units T S_u^-1
    t_cfd = np.zeros((scaled.n, 6)) if t is None else t / s_u
    grid_error = hinf_error_on_grid(response, bt.reduced, GRID_OMEGAS)
    corrected_error = grid_error
    if t is not None:
        r = bt.reduced
        corrected = DescriptorSystem(E=r.E, A=r.A, B=r.B, C=r.C, D=scaled.C @ t)
        corrected_error = hinf_error_on_grid(response, corrected, GRID_OMEGAS)
    meta = {
        "order": bt.order,
        "tail_ratio": bt.tail_ratio,
        "error_bound": bt.error_bound,
        "grid_error": grid_error,
        "grid_error_corrected": corrected_error,
        "bt_seconds": bt.seconds,
        "factorizations": int(bt.n_factorizations),
        "correction_seconds": time.perf_counter() - t0,
        "reduced_spectral_abscissa": bt.reduced_spectral_abscissa,
        "method": rs.method,
        **snapshots,
    }
    if path is not None:
        save_bundle(
            Bundle(arrays={"V": bt.V, "W": bt.W, "T": t_cfd, "hsv": bt.hsv}, config={}, meta=meta),
            path,
        )
    return {"V": bt.V, "W": bt.W, "T": t_cfd, "hsv": bt.hsv, **meta}


@dataclass
class ROMStage:
    fom: DescriptorSystem
    a: sp.csr_matrix  # standard-form FOM
    b: np.ndarray
    bw: np.ndarray
    rom: ReducedOrderModel
    gains: Gains
    error_system: ErrorSystem
    reduction: dict  # V, W, T, hsv and the reduction's figures
    fom_eigs: np.ndarray
    a_eps_eigs: np.ndarray
    seconds: float


def estimator_gust_noise(
    model: AeroVehicleModel, rom: ReducedOrderModel, cs: ControlSettings
) -> np.ndarray | None:
    """The wind's process weight of L (:func:`offline.synthesis.gains.gust_process_noise`)
    when ``control.estimator_gust_w20_knots`` > 0, at the trim's airspeed and attitude
    (None: the paper's L). ValueError for a model without a trim (an imported one)."""
    if cs.estimator_gust_w20_knots <= 0.0:
        return None
    meta = model.aero.meta
    if "mach" not in meta or "theta0_rad" not in meta:
        raise ValueError(
            "control.estimator_gust_w20_knots needs our CFD model's trim (mach, theta0_rad); "
            "this model has none: set it to 0"
        )
    v0 = float(meta["mach"]) * SOUND_SPEED_SEA_LEVEL
    return gust_process_noise(
        rom, cs.estimator_gust_w20_knots, cs.estimator_gust_altitude_m, v0,
        float(meta["theta0_rad"]),
    )  # fmt: skip


def build_rom_stage(
    model: AeroVehicleModel,
    config: SynthesisConfig,
    cache: Path | None,
    cluster: ClusterSpec | None = None,
) -> ROMStage:
    """``cluster``: where ``rom.method = "frequency_pod"`` computes its snapshots
    (default: serial in this process)."""
    t0 = time.perf_counter()
    fom = assemble_fom(model.aero)
    a, b, bw = standard_form(fom)
    fom_eigs = rightmost_eigenvalues(a, model.fluid_order)
    red = _reduce_fluid(model, config, cache, cluster or ClusterSpec(workers=0))
    rom = couple_rom(a, b, bw, fom.C, red["V"], red["W"], model.aero.A0, t_cfd=red["T"])
    cs = config.control
    gains = design_gains(
        rom,
        config.disturbance.box,
        config.noise.box,
        dt=cs.dt,
        r_input=cs.r_input,
        q_rigid=cs.q_rigid,
        q_fluid=cs.q_fluid,
        gust_noise=estimator_gust_noise(model, rom, cs),
    )
    err = assemble_error_system(a, b, bw, fom.C, rom, gains.K, gains.L)
    eps_eigs = error_system_eigenvalues(err, model.fluid_order)
    return ROMStage(
        fom=fom,
        a=a,
        b=b,
        bw=bw,
        rom=rom,
        gains=gains,
        error_system=err,
        reduction=red,
        fom_eigs=fom_eigs,
        a_eps_eigs=eps_eigs,
        seconds=time.perf_counter() - t0,
    )
