"""Configuration of the offline pipeline: YAML/dict -> validated dataclasses.

Unknown keys and wrong types are errors that name the field, e.g.
``config: uav.chord must be a positive finite number, got 0``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from offline.cfd.build import CFDConfig
from offline.cfd.mesh import MeshSpec
from offline.cfd.steady import SteadyOptions
from offline.cfd3d.build import WING_STEADY, Wing3DConfig, Wing3DOptions
from offline.cfd3d.mesh import Mesh3DSpec
from offline.synthesis.settings import ControlSettings, ROMSettings, SynthesisConfig
from offline.uav import FlightCondition, UAVParams
from rompc_core.bounds import ConstraintBounds, DisturbanceBounds, NoiseBounds
from rompc_core.euler.flux import FluxOptions


class ConfigError(ValueError):
    """Invalid configuration; the message names the field."""


_SECTIONS = {
    "mesh": MeshSpec,
    "flux": FluxOptions,
    "steady": SteadyOptions,
    "uav": UAVParams,
    "flight": FlightCondition,
}
#: our CFD models: the 2-D section scaled by the span, the 3-D flying wing
CFD_MODELS = ("section2d", "wing3d")
#: the model the main job builds when ``cfd.model`` is not given (issue 14)
DEFAULT_CFD_MODEL = "wing3d"
#: synthesis defaults that differ by CFD model, under what a configuration sets. The
#: wing's Hankel tail at 20 fluid states is 2-10 times ``rom.tail_tol``, so its order
#: comes from the tail criterion (``rom.order`` 0: 35 states on the default mesh,
#: docs/cfd.md section 20); an LU of the wing costs about 45 solves, so each serves 32
#: ADI steps (``rom.shift_reuse``, docs/benchmarks.md). Not for an imported model.
MODEL_SYNTHESIS_DEFAULTS: dict[str, dict[str, dict[str, Any]]] = {
    "section2d": {},
    "wing3d": {"rom": {"order": 0, "shift_reuse": 32}},
}


@dataclasses.dataclass(frozen=True)
class CFDModelChoice:
    """The ``cfd`` section: which of our CFD models the main job builds."""

    model: str = DEFAULT_CFD_MODEL

    def __post_init__(self) -> None:
        if self.model not in CFD_MODELS:
            raise ValueError(
                f"cfd.model must be one of {', '.join(CFD_MODELS)}, got {self.model!r}"
            )


#: the sections that configure each model (flux, steady and flight are shared)
_MODEL_SECTIONS = {
    "section2d": {"mesh": MeshSpec, "uav": UAVParams},
    "wing3d": {"mesh3d": Mesh3DSpec, "wing3d": Wing3DOptions},
}
_SHARED_SECTIONS = {"flux": FluxOptions, "steady": SteadyOptions, "flight": FlightCondition}
CFD_SECTIONS = ("cfd", *_SECTIONS, "mesh3d", "wing3d")  # not for an imported model


_SYNTHESIS_SECTIONS = {
    "rom": ROMSettings,
    "control": ControlSettings,
    "constraints": ConstraintBounds,
    "disturbance": DisturbanceBounds,
    "noise": NoiseBounds,
}


def _build(section: str, cls: type, values: Any, base: Any = None) -> Any:
    """``cls`` from the mapping ``values``; the keys it does not give keep the
    defaults of ``base`` (an instance of ``cls``) or of ``cls``."""
    if values is None:
        return cls() if base is None else base
    if not isinstance(values, dict):
        raise ConfigError(f"config: {section} must be a mapping, got {type(values).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ConfigError(
            f"config: unknown key(s) {', '.join(f'{section}.{k}' for k in unknown)}; "
            f"expected some of {', '.join(sorted(known))}"
        )
    typed = {}
    for key, value in values.items():
        default = known[key].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ConfigError(f"config: {section}.{key} must be true or false, got {value!r}")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"config: {section}.{key} must be an integer, got {value!r}")
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"config: {section}.{key} must be a number, got {value!r}")
            value = float(value)
        typed[key] = value
    try:
        return cls(**typed) if base is None else dataclasses.replace(base, **typed)
    except ValueError as exc:
        raise ConfigError(f"config: {exc}") from exc


def cfd_model_config_from_dict(data: dict | None) -> CFDConfig | Wing3DConfig:
    """The configuration of the CFD model that ``cfd.model`` chooses (default
    :data:`DEFAULT_CFD_MODEL`, the 3-D wing); the other model's sections are refused,
    naming them."""
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError("config: top level must be a mapping")
    choice = _build("cfd", CFDModelChoice, data.get("cfd"))
    other = next(m for m in CFD_MODELS if m != choice.model)
    given = sorted(set(data) & set(_MODEL_SECTIONS[other]))
    if given:
        raise ConfigError(
            f"config: section(s) {', '.join(given)} configure the {other} model, but "
            f"cfd.model is {choice.model}; remove them or set cfd.model={other}"
        )
    if choice.model == "section2d":
        return cfd_config_from_dict({k: v for k, v in data.items() if k != "cfd"})
    _check_top_level(data, {"cfd", "mesh3d", "wing3d", *_SHARED_SECTIONS})
    defaults = {"steady": WING_STEADY}  # the wing's own steady tolerance
    shared = {
        name: _build(name, cls, data.get(name), defaults.get(name))
        for name, cls in _SHARED_SECTIONS.items()
    }
    options = _build("wing3d", Wing3DOptions, data.get("wing3d"))
    mesh = _build("mesh3d", Mesh3DSpec, data.get("mesh3d"))
    try:
        return Wing3DConfig(mesh=mesh, cd0=options.cd0, **shared)
    except ValueError as exc:
        raise ConfigError(f"config: {exc}") from exc


def _check_top_level(data: dict, cfd_sections: set[str]) -> None:
    known = cfd_sections | set(_SYNTHESIS_SECTIONS)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"config: unknown section(s) {', '.join(unknown)}; expected some of "
            f"{', '.join(sorted(known))}"
        )


def cfd_config_from_dict(data: dict | None) -> CFDConfig:
    """The 2-D section's configuration (the ``cfd`` section, if given, must choose it)."""
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError("config: top level must be a mapping")
    if "cfd" in data:
        choice = _build("cfd", CFDModelChoice, data.get("cfd"))
        if choice.model != "section2d":
            raise ConfigError(
                f"config: cfd.model = {choice.model}: this command builds the 2-D section "
                "only (offline.cli run builds the wing)"
            )
        data = {k: v for k, v in data.items() if k != "cfd"}
    known = set(_SECTIONS) | set(_SYNTHESIS_SECTIONS)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"config: unknown section(s) {', '.join(unknown)}; expected some of "
            f"{', '.join(sorted(known))}"
        )
    return CFDConfig(**{name: _build(name, cls, data.get(name)) for name, cls in _SECTIONS.items()})


def cfd_model_name(data: dict | None) -> str:
    """The CFD model that ``data`` chooses (``cfd.model``, default :data:`DEFAULT_CFD_MODEL`)."""
    data = data or {}
    if not isinstance(data, dict):
        raise ConfigError("config: top level must be a mapping")
    return _build("cfd", CFDModelChoice, data.get("cfd")).model


def synthesis_config_from_dict(data: dict | None, model: str | None = None) -> SynthesisConfig:
    """The synthesis sections of a config mapping (the others are checked by
    :func:`cfd_config_from_dict`), over the defaults of our CFD model ``model``
    (:data:`MODEL_SYNTHESIS_DEFAULTS`; None: the plain defaults, as for an imported
    model)."""
    data = data or {}
    defaults = MODEL_SYNTHESIS_DEFAULTS[model] if model is not None else {}
    sections = {}
    for name, cls in _SYNTHESIS_SECTIONS.items():
        given = data.get(name)
        if name in defaults and (given is None or isinstance(given, dict)):
            given = {**defaults[name], **(given or {})}
        sections[name] = _build(name, cls, given)
    return SynthesisConfig(**sections)


def load_config(path: str | Path | None) -> dict:
    """Read a YAML config file (``None``: empty, i.e. all defaults)."""
    if path is None:
        return {}
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config: file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"config: {path} is not valid YAML ({exc})") from exc
    return data or {}
