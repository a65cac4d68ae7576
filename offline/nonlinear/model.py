"""The nonlinear aircraft of our CFD build: its constants and its file.

:func:`aircraft_constants` collects the numbers of
:class:`rompc_core.nonlinear_aircraft.AircraftConstants` from the CFD configuration and
the trim of either CFD model (the 2-D section, the 3-D wing);
:func:`write_nonlinear_aircraft` writes ``nonlinear_aircraft.npz``
(:mod:`rompc_core.nonlinear_file`) next to the controller bundle, tied to its FOM.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline.cfd.build import CFDBuild
from offline.cfd3d.build import Wing3DBuild
from offline.uav import parasite_constant
from rompc_core.euler.geometry import CellGeometry
from rompc_core.euler.geometry3d import CellGeometry3D
from rompc_core.nonlinear_aircraft import AircraftConstants, NonlinearAircraft
from rompc_core.nonlinear_file import FILE_NAME, save_nonlinear_aircraft
from rompc_core.systems import DescriptorSystem


def aircraft_constants(build: CFDBuild | Wing3DBuild) -> AircraftConstants:
    """The constants of the nonlinear model of ``build`` (SI, rad): the 2-D section's or
    the 3-D wing's (its c.g. and MAC in metres, the trim's thrust line)."""
    meta, flight = build.model.meta, build.config.flight
    trim = {
        "mach": float(flight.mach),
        "alpha0": float(meta["alpha0_rad"]),
        "theta0": float(meta["theta0_rad"]),
        "thrust0": float(meta["thrust0_N"]),
        "moment0": float(meta["moment0_Nm"]),
        "density": float(flight.density),
        "sound_speed": float(flight.sound_speed),
        "v0": float(flight.v0),
    }
    if isinstance(build, Wing3DBuild):
        subject = build.subject()
        wing = subject.wing
        return AircraftConstants(
            **trim,
            x_cg=float(wing.x_cg),
            z_cg=float(wing.z_cg),
            chord=float(subject.length),
            span=float(wing.span),
            mass=float(wing.mass),
            inertia_y=float(wing.inertia_y),
            dz_thrust=float(subject.dz_thrust),
            gravity=float(wing.gravity),
            parasite_k=float(subject.parasite_constant()),
        )
    uav = build.config.uav
    return AircraftConstants(
        **trim,
        x_cg=float(uav.x_cg),
        chord=float(uav.chord),
        span=float(uav.span),
        mass=float(uav.mass),
        inertia_y=float(uav.inertia_y),
        dz_thrust=float(uav.dz_thrust),
        gravity=float(uav.gravity),
        parasite_k=float(parasite_constant(uav, flight)),
    )


def _geometry(build: CFDBuild | Wing3DBuild) -> CellGeometry | CellGeometry3D:
    return build.mesh.geometry() if isinstance(build, Wing3DBuild) else build.mesh


def nonlinear_aircraft(build: CFDBuild | Wing3DBuild) -> NonlinearAircraft:
    """The nonlinear aircraft of ``build`` in memory (as the file would load it)."""
    return NonlinearAircraft(
        _geometry(build), aircraft_constants(build), np.asarray(build.model.w0), build.config.flux
    )


def write_nonlinear_aircraft(
    build: CFDBuild | Wing3DBuild, fom: DescriptorSystem, out: str | Path
) -> Path:
    """Write ``out/nonlinear_aircraft.npz`` for ``build`` and its linear FOM ``fom``."""
    path = Path(out) / FILE_NAME
    model = "cfd3d" if isinstance(build, Wing3DBuild) else "cfd"
    save_nonlinear_aircraft(
        path,
        _geometry(build),
        np.asarray(build.model.w0),
        aircraft_constants(build),
        build.config.flux,
        fom,
        config={model: build.config.as_dict()},
    )
    return path
