"""Benchmark of the plant step: backward Euler on the FOM (paper V.C), per solver and mesh level.

Two exact implementations of the same step ``(E - h A) x+ = E x + h (B u + Bw d)``
(:mod:`rompc_core.plant`):

* :class:`BackwardEulerPlant` (full state, one sparse solve a step), with each
  factorisation of ``E - h A`` on offer: our :class:`BorderedLU` (nested dissection
  on the fluid block + 6 x 6 Schur complement), SuperLU on the whole matrix in
  nested-dissection order, plain ``scipy.sparse.linalg.splu`` (COLAMD), and, when
  they are importable, MKL PARDISO (``pypardiso``) and UMFPACK (``cvxopt.umfpack``);
* :class:`ConvolutionPlant` (rigid-body state + fluid kernel): setup = the kernel.

All variants advance the same random input sequence in round-robin order (so a
change of machine load hits them alike); their trajectories are compared (they
must agree to round-off).  Each level also reports the time to stream the factor's
values once (a dot product over a vector of that many doubles): no solve that uses
the factor can be faster than that.  Writes ``out/bench_plant.json`` and the
``plant_step_ms`` keys of ``out/bench.json``::

    .venv/bin/python -m bench.plant_step                 # levels 2 and 3
    .venv/bin/python -m bench.plant_step --levels 2 3 4  # + level 4 (20 min at load 11)
    .venv/bin/python -m bench.plant_step --levels 4 --keep-other-levels  # add a row

Target (issue 5, item 2): plant step on the default level (2) in 1 ms or less.
BLAS runs single-threaded (set before numpy is imported), as in the other benches.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse
import contextlib
import cProfile
import gc
import io
import json
import platform
import pstats
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import scipy
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from bench.common import merge_bench_json
from offline.cfd.build import CFDConfig, build_cfd_model, peak_rss_mb
from offline.cfd.mesh import MeshSpec
from offline.fom import assemble_fom
from rompc_core.fluid_kernel import fluid_kernel
from rompc_core.plant import BackwardEulerPlant, ConvolutionPlant
from rompc_core.sparse_lu import BorderedLU, OrderedLU, grid_permutation
from rompc_core.vehicle import N_RIGID

TARGET_MS = 1.0
DT = 0.01
DEFAULT_LEVEL = 2


def stats(seconds: list[float], scale: float) -> dict:
    a = np.asarray(seconds) * scale
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(np.max(a)),
        "n": int(a.size),
    }


def load_avg() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# --- the factorisations of S = E - h A compared (each has .solve(rhs) and .fill) ---


class SpluFull:
    """``scipy.sparse.linalg.splu`` of the whole step matrix with a SuperLU ordering."""

    def __init__(self, s: sp.spmatrix, permc_spec: str) -> None:
        self._lu = spla.splu(sp.csc_matrix(s), permc_spec=permc_spec)
        self.fill = int(self._lu.L.nnz + self._lu.U.nnz)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return self._lu.solve(rhs)


class NestedDissectionFull:
    """SuperLU of the whole step matrix, fluid in nested-dissection order, rigid last."""

    def __init__(self, s: sp.spmatrix, ni: int, nj: int) -> None:
        perm = grid_permutation(ni, nj, n_extra=N_RIGID, extra_first=True)
        self._lu = OrderedLU(s, perm)
        self.fill = self._lu.fill

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return self._lu.solve(rhs)


class Bordered:
    """:class:`BorderedLU` (what :class:`BackwardEulerPlant` uses with a fluid order)."""

    def __init__(self, s: sp.spmatrix, ni: int, nj: int) -> None:
        self._lu = BorderedLU(s, grid_permutation(ni, nj), n_head=N_RIGID)
        self.fill = self._lu.lu22.fill

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        return self._lu.solve(rhs)


class Pardiso:
    """MKL PARDISO through ``pypardiso`` (its METIS ordering); solve phase 33 only."""

    def __init__(self, s: sp.spmatrix) -> None:
        import pypardiso

        self._a = sp.csr_matrix(s)
        self._a.sort_indices()
        self._p = pypardiso.PyPardisoSolver()
        self._p.factorize(self._a)
        self._p.set_phase(33)
        self.fill = int(self._p.get_iparm(18))

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        # the documented direct call: no per-solve comparison of the matrix
        return self._p._call_pardiso(self._a, np.ascontiguousarray(rhs))


class Umfpack:
    """UMFPACK (SuiteSparse, its own ordering) through ``cvxopt.umfpack``."""

    def __init__(self, s: sp.spmatrix) -> None:
        import cvxopt
        import cvxopt.umfpack as umf

        c = sp.coo_matrix(s)
        self._umf, self._cvx = umf, cvxopt
        self._a = cvxopt.spmatrix(c.data.tolist(), c.row.tolist(), c.col.tolist(), c.shape)
        self._f = umf.numeric(self._a, umf.symbolic(self._a))
        self.fill = -1  # cvxopt does not report it

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        b = self._cvx.matrix(rhs)
        self._umf.solve(self._a, self._f, b)
        return np.asarray(b).ravel()


def solver_variants(s, ni: int, nj: int, with_peers: bool, slow_orderings: bool) -> dict:
    """name -> (factory, note). Peers that are not importable are skipped (and said so)."""
    v = {"BorderedLU (ND + Schur)": (lambda: Bordered(s, ni, nj), "ours, the default")}
    if with_peers:
        v["SuperLU ND, whole matrix"] = (lambda: NestedDissectionFull(s, ni, nj), "ours")
        v["splu COLAMD (plain)"] = (lambda: SpluFull(s, "COLAMD"), "scipy default")
        if slow_orderings:
            v["splu MMD_AT_PLUS_A"] = (lambda: SpluFull(s, "MMD_AT_PLUS_A"), "scipy")
            v["splu MMD_ATA"] = (lambda: SpluFull(s, "MMD_ATA"), "scipy")
        try:
            import pypardiso  # noqa: F401

            v["MKL PARDISO (pypardiso)"] = (lambda: Pardiso(s), "peer")
        except ImportError:
            print("  (pypardiso not importable: PARDISO skipped)")
        try:
            import cvxopt.umfpack  # noqa: F401

            v["UMFPACK (cvxopt)"] = (lambda: Umfpack(s), "peer")
        except ImportError:
            print("  (cvxopt not importable: UMFPACK skipped)")
    return v


def stream_floor_ms(n_values: int, repeats: int = 20) -> float:
    """Median time of one pass over ``n_values`` doubles (a dot product): the memory
    traffic a triangular solve with that many factor entries cannot avoid."""
    a = np.random.default_rng(0).random(n_values)
    b = a.copy()
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        a @ b
        t.append(time.perf_counter() - t0)
    return float(np.median(t) * 1e3)


def step_breakdown(plant: BackwardEulerPlant, x, u, d, repeats: int) -> dict:
    """Where a BorderedLU step goes (median ms of each part, same arrays as ``step``)."""
    blu: BorderedLU = plant.solver._lu
    h = blu.n_head
    rhs = plant._e @ x + plant._hb @ u + plant._hbw @ d
    b2 = rhs[h:]
    t2 = blu.lu22.solve(b2)
    x1 = np.linalg.solve(blu.schur, rhs[:h] - blu.m12 @ t2)
    raw = blu.lu22._lu
    permuted = b2[blu.lu22.perm]
    parts = {
        "E @ x + hB u + hBw d": lambda: plant._e @ x + plant._hb @ u + plant._hbw @ d,
        "permute rhs / solution (gather + scatter)": lambda: b2[blu.lu22.perm],
        "SuperLU triangular solves (fluid block)": lambda: raw.solve(permuted),
        "Schur: M12 t2, 6x6 solve, Y21 x1, concatenate": lambda: np.concatenate(
            [np.linalg.solve(blu.schur, rhs[:h] - blu.m12 @ t2), t2 - blu.y21 @ x1]
        ),
        "whole step": lambda: plant.step(x, u, d),
    }
    out = {}
    for name, f in parts.items():
        f()
        t = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            t.append(time.perf_counter() - t0)
        out[name] = float(np.median(t) * 1e3)
    return out


def profile_step(plant: BackwardEulerPlant, x, u, d, steps: int) -> str:
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(steps):
        x = plant.step(x, u, d)
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("tottime").print_stats(8)
    return buf.getvalue()


def bench_level(level: int, args) -> dict:
    t0 = time.perf_counter()
    build = build_cfd_model(CFDConfig(mesh=MeshSpec(level=level)), cache_dir=args.cache_dir)
    model_s = time.perf_counter() - t0
    fom = assemble_fom(build.model)
    ni, nj = build.mesh.ni, build.mesh.nj
    n_cfd = build.model.n_cfd
    print(f"level {level}: n_CFD {n_cfd:,} (model {'cached' if build.cached else 'built'})")
    s = (fom.E - DT * fom.A).tocsr()
    default = level == DEFAULT_LEVEL
    steps = args.steps if default else max(20, int(args.steps * 10240 / n_cfd / 2))
    variants = solver_variants(s, ni, nj, with_peers=default, slow_orderings=args.slow_orderings)
    rng = np.random.default_rng(5)
    us = rng.uniform(-20.0, 20.0, (steps, 2))
    ds = rng.uniform(-1.0, 1.0, (steps, 3))
    x0 = np.zeros(fom.n)
    x0[:N_RIGID] = [3.0, -2.0, 0.02, 0.5, -0.3, 0.01]

    plants, solvers_out = {}, {}
    for name, (factory, note) in variants.items():
        gc.collect()
        t = time.perf_counter()
        lu = factory()
        fact = time.perf_counter() - t
        plant = BackwardEulerPlant(fom, DT, lu=lu)
        plant.reset(x0)
        plants[name] = plant
        solvers_out[name] = {"note": note, "factorisation_s": fact, "fill": lu.fill}
        print(f"  {name:28s} factorised in {fact:6.2f} s, fill {lu.fill:,}", flush=True)
    times = {name: [] for name in plants}
    load0 = load_avg()
    for k in range(steps):
        for name, plant in plants.items():
            t = time.perf_counter()
            plant.advance(us[k], ds[k])
            times[name].append(time.perf_counter() - t)
    ref = plants["BorderedLU (ND + Schur)"]
    ref_x = ref._x
    for name, plant in plants.items():
        dev = float(np.max(np.abs(plant._x - ref_x)) / np.max(np.abs(ref_x)))
        solvers_out[name]["step_ms"] = stats(times[name], 1e3)
        solvers_out[name]["max_rel_diff_to_bordered"] = dev
        st = solvers_out[name]["step_ms"]
        print(
            f"  {name:28s} step median {st['median']:8.3f} ms  p99 {st['p99']:8.3f}"
            f"  max {st['max']:8.3f}   rel. diff {dev:.1e}",
            flush=True,
        )
    load1 = load_avg()
    fill = solvers_out["BorderedLU (ND + Schur)"]["fill"]
    row = {
        "level": level,
        "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "n_cfd": n_cfd,
        "n_fom": fom.n,
        "model_load_or_build_s": model_s,
        "steps": steps,
        "load_avg_before_after": [load0, load1],
        "backward_euler": solvers_out,
        "stream_factor_values_once_ms": stream_floor_ms(fill),
    }
    print(f"  one pass over {fill:,} doubles: {row['stream_factor_values_once_ms']:.2f} ms")
    if default:
        x = ref_x.copy()
        row["breakdown_ms"] = step_breakdown(ref, x, us[0], ds[0], repeats=40)
        row["cprofile_top"] = profile_step(ref, x, us[0], ds[0], steps=40)
        for name, ms in row["breakdown_ms"].items():
            print(f"    {name:48s} {ms:8.3f} ms")
    ref_x = ref_x.copy()
    del plants, variants, ref, plant  # free the factorisations before the kernel's own LU
    gc.collect()

    # the convolution plant: kernel (setup), then the same inputs
    t = time.perf_counter()
    kernel = fluid_kernel(fom, DT, grid_permutation(ni, nj), max_lags=20000)
    setup = time.perf_counter() - t
    conv = ConvolutionPlant(fom, DT, kernel=kernel)
    conv.reset(x0)
    conv_steps = max(steps, args.conv_steps)
    ct = []
    qs = []
    for k in range(conv_steps):
        t = time.perf_counter()
        conv.advance(us[k % steps], ds[k % steps])
        ct.append(time.perf_counter() - t)
        if k < steps:
            qs.append(conv.measure())
    dev = float(
        np.max(np.abs(qs[-1] - ref_x[:N_RIGID])) / (np.max(np.abs(ref_x[:N_RIGID])) + 1e-300)
    )
    row["convolution"] = {
        "setup_s": setup,
        "lags": kernel.lags,
        "truncation": kernel.truncation,
        "step_us": stats(ct, 1e6),
        "rel_diff_to_bordered_after_steps": dev,
    }
    c = row["convolution"]
    print(
        f"  ConvolutionPlant: kernel {c['lags']} lags in {setup:.1f} s; step median "
        f"{c['step_us']['median']:.1f} us p99 {c['step_us']['p99']:.1f} max "
        f"{c['step_us']['max']:.1f}; rigid state vs BorderedLU after {steps} steps {dev:.1e}",
        flush=True,
    )
    row["peak_rss_mb"] = peak_rss_mb()
    return row


def print_tables(rows: list[dict]) -> None:
    d = next((r for r in rows if r["level"] == DEFAULT_LEVEL), None)
    if d:
        print("\n| solver (default level) | factorisation (s) | fill | median (ms) | p99 | max |")
        print("|---|---|---|---|---|---|")
        for name, v in d["backward_euler"].items():
            st = v["step_ms"]
            fill = f"{v['fill']:,}" if v["fill"] >= 0 else "n/a"
            print(
                f"| {name} | {v['factorisation_s']:.2f} | {fill} | {st['median']:.2f} | "
                f"{st['p99']:.2f} | {st['max']:.2f} |"
            )
        c = d["convolution"]["step_us"]
        print(
            f"| ConvolutionPlant | {d['convolution']['setup_s']:.1f} (kernel) | "
            f"{d['convolution']['lags']} lags | {c['median'] / 1e3:.4f} | "
            f"{c['p99'] / 1e3:.4f} | {c['max'] / 1e3:.4f} |"
        )
    print(
        "\n| level | n_CFD | BorderedLU factorisation (s) | fill | BE step median / p99 (ms) |"
        " one pass over fill (ms) | kernel setup (s) | lags | convolution step median / p99 (us) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        b = r["backward_euler"]["BorderedLU (ND + Schur)"]
        c = r["convolution"]
        print(
            f"| {r['level']} | {r['n_cfd']:,} | {b['factorisation_s']:.2f} | {b['fill']:,} | "
            f"{b['step_ms']['median']:.2f} / {b['step_ms']['p99']:.2f} | "
            f"{r['stream_factor_values_once_ms']:.2f} | {c['setup_s']:.1f} | {c['lags']} | "
            f"{c['step_us']['median']:.1f} / {c['step_us']['p99']:.1f} |"
        )


def update_bench_json(path: Path, row: dict) -> None:
    """Set this bench's keys of ``out/bench.json`` (DESIGN §8), keeping the others."""
    data: dict = {}
    c = row["convolution"]["step_us"]
    data["plant_step_ms"] = {k: c[k] / 1e3 for k in ("median", "p99", "max")}
    data["plant_step_ms_note"] = (
        "ConvolutionPlant (exact backward Euler, the plant node's); the full-state "
        "sparse solve is plant_step_ms_full_state"
    )
    b = row["backward_euler"]["BorderedLU (ND + Schur)"]["step_ms"]
    data["plant_step_ms_full_state"] = {k: b[k] for k in ("median", "p99", "max")}
    peers = {
        name: {k: v["step_ms"][k] for k in ("median", "p99", "max")}
        for name, v in row["backward_euler"].items()
    }
    data["plant_peers"] = peers
    merge_bench_json(path, data)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[2, 3])
    parser.add_argument("--steps", type=int, default=200, help="BE steps at the default level")
    parser.add_argument("--conv-steps", type=int, default=3000)
    parser.add_argument("--slow-orderings", action="store_true", help="+ SuperLU's MMD orders")
    parser.add_argument("--cache-dir", default=".cache/offline")
    parser.add_argument("--out", default="out/bench_plant.json")
    parser.add_argument(
        "--keep-other-levels",
        action="store_true",
        help="keep the rows of levels not run now from the existing --out file",
    )
    parser.add_argument("--bench-json", default="out/bench.json")
    args = parser.parse_args(argv)
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    rows = [bench_level(level, args) for level in args.levels]
    out = Path(args.out)
    if args.keep_other_levels and out.is_file():
        kept = [r for r in json.loads(out.read_text())["levels"] if r["level"] not in args.levels]
        rows = sorted(rows + kept, key=lambda r: r["level"])
    print_tables(rows)
    versions = {"numpy": np.__version__, "scipy": scipy.__version__}
    for mod in ("pypardiso", "cvxopt", "mkl"):
        with contextlib.suppress(PackageNotFoundError):  # not installed: not compared
            versions[mod] = version(mod)
    result = {
        "started_utc": started,
        "machine": {
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "platform": platform.platform(),
            "processor": platform.processor(),
            "versions": versions,
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        },
        "target_ms_default_level": TARGET_MS,
        "levels": rows,
    }
    d = next((r for r in rows if r["level"] == DEFAULT_LEVEL), None)
    if d:
        conv_ms = d["convolution"]["step_us"]["median"] / 1e3
        full_ms = d["backward_euler"]["BorderedLU (ND + Schur)"]["step_ms"]["median"]
        result["target_met_convolution_plant"] = conv_ms <= TARGET_MS
        result["target_met_full_state"] = full_ms <= TARGET_MS
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {out}")
    if d:
        update_bench_json(Path(args.bench_json), d)
        print(f"updated plant_step_ms in {args.bench_json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
