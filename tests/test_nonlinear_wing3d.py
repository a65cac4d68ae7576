"""The nonlinear plant on the 3-D wing (issues 14 and 19), on its coarsest mesh (level 0,
n_CFD 1,280): what is the wing's own, the aircraft of the build and its 3-D file. The
checks that hold for either CFD model (the Jacobian at trim and anywhere, trim and
free stream as steady states, quadratic convergence to the linear FOM, Newton, the file
round trip) run on the wing too, in tests/test_nonlinear_plant.py."""

from __future__ import annotations

import numpy as np
import pytest

from offline.fom import assemble_fom
from offline.nonlinear.model import nonlinear_aircraft, write_nonlinear_aircraft
from rompc_core.bundle import bundle_schema
from rompc_core.euler.geometry3d import geometry3d_from_arrays
from rompc_core.nonlinear_file import SCHEMA_3D, load_nonlinear_aircraft
from rompc_core.nonlinear_plant import fom_digest


@pytest.fixture(scope="module")
def wing(wing3d_level0):
    """(build, linear FOM, nonlinear aircraft) of the level-0 wing."""
    build = wing3d_level0
    return build, assemble_fom(build.model), nonlinear_aircraft(build)


def test_the_aircraft_is_the_3d_model_of_the_build(wing):
    build, fom, aircraft = wing
    c = aircraft.constants
    assert aircraft.dimension == 3 and aircraft.n_fluid == build.model.n_cfd == 1280
    assert (c.x_cg, c.z_cg) == (build.config.vehicle.x_cg, build.config.vehicle.z_cg)
    assert c.chord == pytest.approx(build.config.vehicle.mac, rel=1e-15)
    # E of the nonlinear model is the linear FOM's: A0 = L^3 diag(volumes)
    np.testing.assert_array_equal(aircraft.e_diagonal, fom.E.diagonal())
    np.testing.assert_array_equal(aircraft.fluid_order(), build.problem().fill_order())


def test_the_3d_file_has_its_own_schema_and_refuses_a_bad_geometry(wing, tmp_path):
    build, fom, _ = wing
    path = write_nonlinear_aircraft(build, fom, tmp_path)
    assert bundle_schema(path) == SCHEMA_3D
    loaded, digest = load_nonlinear_aircraft(path)
    assert digest == fom_digest(fom) and loaded.dimension == 3
    g = build.mesh.geometry()
    arrays = g.arrays()
    with pytest.raises(ValueError, match="jface_area must have shape"):
        geometry3d_from_arrays({**arrays, "jface_area": arrays["kface_area"]}, g.k_tip, g.mac)
    with pytest.raises(ValueError, match="k_tip must be an integer"):
        geometry3d_from_arrays(arrays, g.shape[2] + 1, g.mac)
    with pytest.raises(ValueError, match="mac must be a positive number"):
        geometry3d_from_arrays(arrays, g.k_tip, -1.0)
