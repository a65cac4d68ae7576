"""Benchmark of the gain design's loop model (offline.synthesis.gain_design) on the
default model: one evaluation of the closed loop's impulse responses three ways.

    .venv/bin/python -m bench.gain_design            # 5 repeats each
    .venv/bin/python -m bench.gain_design --repeats 3

Per evaluation (the median of the repeats), at the LQR gains, over 2 tau = 2,000 MPC
steps (10,000 substeps):

- ``model``: :class:`LoopModel` (realised kernel, fused loop), what the search calls;
- ``realisation_stepped``: the realised kernel stepped through ``closed_loop_responses``;
- ``kernel``: ``closed_loop_responses`` with the fluid kernel itself (the exact evaluations).

Also the realisation's order and kernel error, and the largest relative difference of
the model's r-part coefficients from the kernel's. Writes ``docs/benchmarks/gain_design.json``
(with machine and date).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import time
from pathlib import Path

import numpy as np

from bench.common import machine
from offline.aero_model import model_from_cfd
from offline.artifacts import write_json
from offline.cfd.build import build_cfd_model
from offline.config import cfd_config_from_dict, load_config, synthesis_config_from_dict
from offline.synthesis.gain_design import KernelRealisation, LoopModel
from offline.synthesis.rom_stage import build_rom_stage
from offline.synthesis.tightening import KernelStepper, closed_loop_responses
from rompc_core.fluid_kernel import fluid_kernel
from rompc_core.vehicle import N_RIGID


class RealisedKernelStepper(KernelStepper):
    """The realised kernel through :class:`KernelStepper`'s interface (this benchmark's
    middle column): ``conv_k = C s_k``, ``s_k = A s_{k-1} + B q_k``."""

    def __init__(self, kernel, real: KernelRealisation) -> None:
        super().__init__(kernel)
        self.real = real
        self.lags = 0

    def start(self, cols: int, steps: int, initial: np.ndarray) -> None:
        self.q = np.zeros((N_RIGID, cols))
        self.q[:, initial] = np.eye(N_RIGID)
        self.s = np.zeros((self.real.A.shape[0], cols))
        self.k = 0

    def step(self, u: np.ndarray, d: np.ndarray) -> None:
        kern, r = self.kernel, self.real
        if self.k > 0:
            self.s = r.A @ self.s + r.B @ self.q
        rhs = kern.e11 @ self.q + kern.hb1 @ u + kern.hbw1 @ d + r.C @ self.s
        self.q = self._sig_inv @ rhs
        self.k += 1


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cache", default=".cache/offline")
    parser.add_argument("--out", default="docs/benchmarks/gain_design.json")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    cache = Path(args.cache)
    data = load_config(None)
    model = model_from_cfd(build_cfd_model(cfd_config_from_dict(data), cache_dir=cache))
    syn = synthesis_config_from_dict(data)
    stage = build_rom_stage(model, syn, cache)
    cs = syn.control
    kernel = fluid_kernel(stage.fom, cs.substep, model.fluid_order, max_lags=cs.substeps * cs.tau)
    t0 = time.perf_counter()
    real = KernelRealisation.of(kernel)
    realise_s = time.perf_counter() - t0
    rom, g = stage.rom, stage.gains
    w_box = np.concatenate([syn.disturbance.box, syn.noise.box])
    loop = LoopModel(kernel, real, rom, w_box, cs.substep, cs.substeps, cs.tau, 2 * cs.tau)
    steps = cs.substeps * 2 * cs.tau

    def stepped(stepper):
        return closed_loop_responses(
            stepper, rom.Ar, rom.Br, rom.Cr, g.K, g.L, cs.substep, cs.substeps, cs.tau,
            steps=steps,
        )  # fmt: skip

    coeff, _, _ = loop.responses(g.K, g.L)
    resp = stepped(KernelStepper(kernel))
    ref = np.ascontiguousarray(resp.c_r[:, ::-1].transpose(2, 0, 1, 3)).reshape(coeff.shape)
    result = {
        "what": "seconds per evaluation of the loop's impulse responses (median), LQR gains",
        "steps": steps,
        "repeats": args.repeats,
        "seconds": {
            "model": _median_seconds(lambda: loop.responses(g.K, g.L), args.repeats),
            "realisation_stepped": _median_seconds(
                lambda: stepped(RealisedKernelStepper(kernel, real)), args.repeats
            ),
            "kernel": _median_seconds(lambda: stepped(KernelStepper(kernel)), args.repeats),
        },
        "realisation_order": int(real.A.shape[0]),
        "realisation_kernel_error": real.kernel_error,
        "realisation_seconds": realise_s,
        "kernel_lags": int(kernel.lags),
        "model_coeff_rel_diff": float(np.max(np.abs(coeff - ref)) / np.max(np.abs(ref))),
        "machine": machine(),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(json.dumps({k: result[k] for k in ("seconds", "realisation_order")}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
