"""The nonlinear aircraft of our CFD build: its constants and its file.

:func:`aircraft_constants` collects the numbers of
:class:`rompc_core.nonlinear_aircraft.AircraftConstants` from the CFD configuration and
the trim; :func:`write_nonlinear_aircraft` writes ``nonlinear_aircraft.npz``
(:mod:`rompc_core.nonlinear_file`) next to the controller bundle, tied to its FOM.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from offline.cfd.build import CFDBuild
from offline.uav import parasite_constant
from rompc_core.nonlinear_aircraft import AircraftConstants, NonlinearAircraft
from rompc_core.nonlinear_file import FILE_NAME, save_nonlinear_aircraft
from rompc_core.systems import DescriptorSystem


def aircraft_constants(build: CFDBuild) -> AircraftConstants:
    """The constants of the nonlinear model of ``build`` (SI, rad)."""
    cfg, meta = build.config, build.model.meta
    uav, flight = cfg.uav, cfg.flight
    return AircraftConstants(
        mach=float(flight.mach),
        alpha0=float(meta["alpha0_rad"]),
        theta0=float(meta["theta0_rad"]),
        thrust0=float(meta["thrust0_N"]),
        moment0=float(meta["moment0_Nm"]),
        x_cg=float(uav.x_cg),
        chord=float(uav.chord),
        span=float(uav.span),
        density=float(flight.density),
        sound_speed=float(flight.sound_speed),
        v0=float(flight.v0),
        mass=float(uav.mass),
        inertia_y=float(uav.inertia_y),
        dz_thrust=float(uav.dz_thrust),
        gravity=float(uav.gravity),
        parasite_k=float(parasite_constant(uav, flight)),
    )


def nonlinear_aircraft(build: CFDBuild) -> NonlinearAircraft:
    """The nonlinear aircraft of ``build`` in memory (as the file would load it)."""
    return NonlinearAircraft(
        build.mesh, aircraft_constants(build), np.asarray(build.model.w0), build.config.flux
    )


def write_nonlinear_aircraft(build: CFDBuild, fom: DescriptorSystem, out: str | Path) -> Path:
    """Write ``out/nonlinear_aircraft.npz`` for ``build`` and its linear FOM ``fom``."""
    path = Path(out) / FILE_NAME
    save_nonlinear_aircraft(
        path,
        build.mesh,
        np.asarray(build.model.w0),
        aircraft_constants(build),
        build.config.flux,
        fom,
        config={"cfd": build.config.as_dict()},
    )
    return path
