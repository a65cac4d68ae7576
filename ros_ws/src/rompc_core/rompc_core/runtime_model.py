"""What the graph's nodes need of a controller bundle, whichever its kind.

Two kinds of bundle fly on the node graph:

* ``"uav"``: the UAV's (schema ``controller/4``, :mod:`rompc_core.controller_bundle`): our
  rigid body (eq. 4) coupled to an aerodynamic model, the measurement the six rigid-body
  states, the command ``[T_c, M_c]`` about the glideslope trim;
* ``"lti"``: a generic LTI plant ``E x' = A x + B u + Bw w``, ``y = C x + D u + Dw w``
  (schema ``lti-controller/1``, :mod:`rompc_core.lti_bundle`, model interface (b)), in
  deviation coordinates: no trim, the measurement ``y`` (p) and the input ``u`` (m).

:func:`load_runtime_model` reads either, by the schema in its header, into a
:class:`RuntimeModel`: the bundle, the closed loop's parts (each built when first used),
the scenarios, the trim the commands are offset by and the kind, which also fixes the
message types of the plant's topics (``msgs_util.wire``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from rompc_core.bundle import BundleError, bundle_schema
from rompc_core.scenarios import Scenario

UAV, LTI = "uav", "lti"


@dataclass(frozen=True)
class RuntimeModel:
    """One bundle as the nodes see it (module docstring)."""

    kind: str  # UAV or LTI
    bundle: Any  # ControllerBundle | LTIControllerBundle
    parts: Any  # rompc_core.assembly.LoopParts | rompc_core.lti_bundle.LTILoopParts
    trim: np.ndarray  # the command on the wire is trim + u (LTI: zeros)
    estimator_output: np.ndarray  # C^r: the prediction that replaces a lost measurement
    scenario_names: tuple[str, ...]

    @property
    def n_outputs(self) -> int:
        """Entries of the measurement ``y``."""
        return int(self.estimator_output.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.trim.size)

    @property
    def default_scenario(self) -> str:
        return self.scenario_names[0]

    def scenario(self, name: str) -> Scenario:
        """The initial conditions ``name`` (one of :attr:`scenario_names`); else ValueError."""
        if name not in self.scenario_names:
            raise ValueError(
                f"unknown scenario {name!r} for a {self.kind} bundle; expected one of "
                f"{', '.join(self.scenario_names)}"
            )
        if self.kind == UAV:
            from rompc_core.assembly import scenario_from_bundle

            return scenario_from_bundle(self.bundle, name)
        from rompc_core.lti_bundle import lti_scenario

        return lti_scenario(self.bundle)


def runtime_model(bundle: Any) -> RuntimeModel:
    """The :class:`RuntimeModel` of a loaded bundle of either kind."""
    from rompc_core.controller_bundle import ControllerBundle
    from rompc_core.lti_bundle import LTIControllerBundle, lti_loop_parts

    if isinstance(bundle, ControllerBundle):
        from rompc_core.assembly import SCENARIO_NAMES, loop_parts

        return RuntimeModel(
            kind=UAV,
            bundle=bundle,
            parts=loop_parts(bundle),
            trim=bundle.trim,
            estimator_output=np.asarray(bundle.rom_Cr, dtype=float),
            scenario_names=SCENARIO_NAMES,
        )
    if isinstance(bundle, LTIControllerBundle):
        return RuntimeModel(
            kind=LTI,
            bundle=bundle,
            parts=lti_loop_parts(bundle),
            trim=np.zeros(np.asarray(bundle.u_box).size),
            estimator_output=np.asarray(bundle.rom_C, dtype=float),
            scenario_names=("spec",),
        )
    raise TypeError(f"not a controller bundle: {type(bundle).__name__}")


def load_runtime_model(
    path: str | os.PathLike, expected_config_hash: str | None = None
) -> RuntimeModel:
    """Load a controller bundle of either kind (by the schema in its header) and validate
    it; :class:`BundleError` names what is wrong."""
    from rompc_core import controller_bundle, lti_bundle

    schema = bundle_schema(path)
    if schema == lti_bundle.SCHEMA:
        b = lti_bundle.load_lti_bundle(path, expected_config_hash)
    elif schema == controller_bundle.SCHEMA or schema is None:
        # None: no readable header; the UAV loader says what is wrong with the file
        b = controller_bundle.load_controller_bundle(path, expected_config_hash)
    else:
        raise BundleError(
            f"{path}: schema {schema!r}, expected {controller_bundle.SCHEMA!r} (the UAV) or "
            f"{lti_bundle.SCHEMA!r} (a generic LTI plant); rebuild the bundle"
        )
    return runtime_model(b)
