"""Campaign specification of the Monte Carlo check of the tightening guarantees.

A campaign flies scenarios A and B (paper V.C) many times with the disturbance ``d``
and the noise ``v`` drawn every substep in their boxes (paper V), and checks the
guarantee of paper IV.E: no violation of the original constraints, and for every
row ``i`` of the tightening (DESIGN.md §5) the observed ``|H^f e|`` (states) or
``|K d|`` (inputs) stays below the error bound ``Delta_i`` of the Table 1 analogue.

Everything a run depends on is fixed by the spec and the run's key
``(scenario, index)``:

* the draw mode: ``"vertices"`` (every component at ``+-bound``) for a fixed fraction
  ``vertex_fraction`` of the indices, spread evenly (:func:`draw_mode`), ``"uniform"``
  otherwise; the same mode for ``d`` and ``v``;
* the seed: a :class:`numpy.random.SeedSequence` of ``(base_seed, scenario, index)``
  (:func:`run_seed`); nothing else (no worker id, no clock) enters a run.

So a run's record is the same whatever the number of workers and whichever runs
were done before.  The *number* of runs and the scenario list are not part of the
campaign's identity (:meth:`CampaignSpec.identity`): a campaign of 300 runs reuses
the first 200 of an earlier one with the same identity.
"""

from __future__ import annotations

import functools
import hashlib
import math
import zlib
from dataclasses import asdict, dataclass

import numpy as np

from offline.artifacts import source_digest
from rompc_core.assembly import SCENARIO_NAMES
from rompc_core.controller_bundle import ControllerBundle

SCHEMA = "montecarlo/1"
# the sources that decide a run's numbers: the closed loop, the scenario runner, the
# settings and this package's per-run code (a change in any of them is a new campaign)
CODE_FILES = (
    "rompc_core:*.py",
    "fom.py",
    "synthesis/settings.py",
    "reports/scenario_report.py",
    "montecarlo/spec.py",
    "montecarlo/run.py",
)
DRAWS = ("uniform", "vertices")
# zero failures in 1,108 runs bound the failure probability by 1 - 0.05^(1/1108) = 0.27 %
# at 95 % confidence: at least 99.73 % (3 sigma) of flights keep the guarantee
DEFAULT_RUNS = 1108
BOUNDS_AT = "all"  # the errors are checked against their bounds at every 0.01 s substep


class SpecError(ValueError):
    """A campaign parameter is invalid, or a campaign folder belongs to another spec."""


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign flies (module docstring).

    ``bundle_digest`` identifies the controller bundle's contents
    (:func:`bundle_digest`); ``duration`` is the time after the MPC takes over, s.
    """

    bundle_digest: str
    code_digest: str
    scenarios: tuple[str, ...] = SCENARIO_NAMES
    runs: int = DEFAULT_RUNS
    vertex_fraction: float = 0.25
    duration: float = 40.0
    base_seed: int = 0

    def __post_init__(self) -> None:
        scen = tuple(self.scenarios)
        object.__setattr__(self, "scenarios", scen)
        if not scen:
            raise SpecError("scenarios: at least one scenario is needed")
        bad = [s for s in scen if s not in SCENARIO_NAMES]
        if bad:
            raise SpecError(
                f"scenarios: unknown {', '.join(map(repr, bad))}; expected a subset of "
                f"{', '.join(SCENARIO_NAMES)}"
            )
        if len(set(scen)) != len(scen):
            raise SpecError(f"scenarios: each scenario once, got {', '.join(scen)}")
        if isinstance(self.runs, bool) or int(self.runs) != self.runs or self.runs < 1:
            raise SpecError(f"runs must be a positive integer, got {self.runs!r}")
        object.__setattr__(self, "runs", int(self.runs))
        f = float(self.vertex_fraction)
        if not 0.0 <= f <= 1.0:
            raise SpecError(f"vertex_fraction must be in [0, 1], got {self.vertex_fraction!r}")
        object.__setattr__(self, "vertex_fraction", f)
        d = float(self.duration)
        # whole MPC steps of 0.05 s; simulate() checks it against the bundle's dt as well
        if not math.isfinite(d) or d <= 0.0 or abs(round(d / 0.05) * 0.05 - d) > 1e-9:
            raise SpecError(
                f"duration must be a positive multiple of 0.05 s, got {self.duration!r}"
            )
        object.__setattr__(self, "duration", d)
        if (
            isinstance(self.base_seed, bool)
            or int(self.base_seed) != self.base_seed
            or self.base_seed < 0
        ):
            raise SpecError(f"base_seed must be a non-negative integer, got {self.base_seed!r}")
        object.__setattr__(self, "base_seed", int(self.base_seed))
        for name in ("bundle_digest", "code_digest"):
            value = getattr(self, name)
            if not isinstance(value, str) or len(value) < 16:
                raise SpecError(f"{name} must be a hex digest, got {value!r}")

    def identity(self) -> dict:
        """What decides every run's record (not how many runs nor which scenarios)."""
        return {
            "schema": SCHEMA,
            "bundle_digest": self.bundle_digest,
            "code_digest": self.code_digest,
            "vertex_fraction": self.vertex_fraction,
            "duration": self.duration,
            "base_seed": self.base_seed,
            "bounds_at": BOUNDS_AT,
        }

    def hash(self) -> str:
        """16 hex digits of the SHA-256 of :meth:`identity`; names the campaign folder."""
        text = repr(sorted(self.identity().items()))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def keys(self) -> list[tuple[str, int]]:
        """``(scenario, index)`` of every run, scenario by scenario."""
        return [(s, i) for s in self.scenarios for i in range(self.runs)]

    def as_dict(self) -> dict:
        return asdict(self) | {"scenarios": list(self.scenarios), "hash": self.hash()}


def draw_mode(index: int, vertex_fraction: float) -> str:
    """``"vertices"`` for run ``index`` iff ``floor((i+1) f) > floor(i f)``: exactly
    ``floor(n f)`` vertex runs among the first ``n``, evenly spread, for every ``n``."""
    f = float(vertex_fraction)
    return "vertices" if math.floor((index + 1) * f) > math.floor(index * f) else "uniform"


def run_seed(base_seed: int, scenario: str, index: int) -> int:
    """The simulator seed of run ``(scenario, index)``: 64 bits of a SeedSequence of
    ``(base_seed, crc32(scenario), index)``, independent streams for every key."""
    ss = np.random.SeedSequence([int(base_seed), zlib.crc32(scenario.encode()), int(index)])
    lo, hi = ss.generate_state(2, np.uint32)
    return int(lo) | (int(hi) << 32)


def bundle_digest(b: ControllerBundle) -> str:
    """SHA-256 of the bundle's arrays (names, dtypes, shapes, bytes) and meta."""
    import scipy.sparse as sp

    h = hashlib.sha256()
    for name in sorted(b.arrays):
        value = b.arrays[name]
        parts = (
            (value.data, value.indices, value.indptr, np.array(value.shape))
            if sp.issparse(value)
            else (np.asarray(value),)
        )
        h.update(name.encode())
        for a in parts:
            a = np.ascontiguousarray(a)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    h.update(repr(sorted((k, repr(v)) for k, v in b.meta.items())).encode())
    return h.hexdigest()


@functools.cache
def code_digest() -> str:
    """Digest of the :data:`CODE_FILES` sources (:func:`offline.artifacts.source_digest`),
    cached per process; each record carries its worker's, so a worker running other code
    is detected."""
    return source_digest(*CODE_FILES)
