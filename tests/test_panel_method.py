"""The 3-D potential-flow panel method (offline/cfd3d/panel_method.py): the thick-wing reference.

The element integrals against quadrature; the sphere in uniform flow against the exact
``Cp = 1 - (9/4) sin^2 theta``; the thin limit against the vortex lattice; the thickness
effect on a high-aspect-ratio wing against lifting-line theory with the 2-D thickness
correction; refinement on the vehicle's thick wing; dropped degenerate panels; Goethert's
rule against the vortex lattice's; the surface against the 3-D Euler mesh's wall.
Tolerances are the measured errors with a margin, justified at each test.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offline.cfd3d.mesh import HalfWing, Mesh3DSpec, build_mesh3d
from offline.cfd3d.panel_method import (
    PanelGeometry,
    PanelGrid,
    PanelResult,
    ReferenceGeometry,
    _TriangleSet,
    refinement_study,
    solve,
    solve_wing,
    sphere_surface,
    triangle_potentials,
    wing_surface,
)
from offline.theory import vortex_lattice as vlm
from offline.wing3d.vehicle import equivalent_planform

#: the cruise Mach number of the 3-D Euler model (30.48 m/s, sea level)
MACH = 30.48 / 340.294


def _relative(value: float, reference: float) -> float:
    return value / reference - 1.0


# ---- element integrals ------------------------------------------------------------------


def test_triangle_potentials_match_quadrature():
    """Solid angle and ``int dS/r`` of a triangle at points above, below, near and in its
    plane, against a midpoint rule on 2 x 400^2 sub-triangles (error ~1e-7 here)."""
    rng = np.random.default_rng(14)
    a, b, c = np.array([0.1, -0.2, 0.05]), np.array([1.2, 0.1, 0.3]), np.array([0.3, 0.9, -0.2])
    tri = _TriangleSet.build(np.stack([a, b, c])[:, :, None])
    n = 400
    grid = (np.arange(n) + 1.0 / 3.0) / n
    u, v = np.meshgrid(grid, grid, indexing="ij")
    up, vp = np.meshgrid(grid + 1.0 / (3.0 * n), grid + 1.0 / (3.0 * n), indexing="ij")
    uu = np.concatenate([u[u + v < 1.0], up[up + vp < 1.0]])
    vv = np.concatenate([v[u + v < 1.0], vp[up + vp < 1.0]])
    q = a[None] + uu[:, None] * (b - a)[None] + vv[:, None] * (c - a)[None]
    twice = np.cross(b - a, c - a)
    unit = twice / np.linalg.norm(twice)
    weight = 0.5 * np.linalg.norm(twice) / uu.size
    points = np.vstack(
        [
            rng.uniform(-1.0, 2.0, size=(4, 3)),
            [[0.5, 0.3, 0.7], [0.5, 0.3, -0.4], [0.4, 0.2, 0.02], [-1.0, 2.0, 0.0]],
        ]
    )
    omega, source = triangle_potentials(points.T, tri)
    for p, o, s in zip(points, omega[:, 0], source[:, 0], strict=True):
        d = p[None] - q
        r = np.linalg.norm(d, axis=1)
        assert o == pytest.approx((weight * (d @ unit) / r**3).sum(), abs=1e-5)
        assert s == pytest.approx((weight / r).sum(), rel=1e-5)


# ---- sphere -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def spheres() -> dict[int, PanelResult]:
    """Unit sphere, right half, panelled without fore-and-aft symmetry (``skew`` 0.3), at
    24 x 12 and 48 x 24 panels; non-lifting (no wake)."""
    ref = ReferenceGeometry(area=math.pi, span=2.0, mac=2.0, x_le_mac=-1.0)
    return {n: solve(sphere_surface(1.0, 2 * n, n, skew=0.3), ref, lifting=False) for n in (12, 24)}


@pytest.mark.parametrize("alpha_deg", [0.0, 30.0, 90.0])
def test_sphere_pressure_and_zero_force(spheres, alpha_deg):
    """``Cp = 1 - (9/4) (1 - (r.V)^2)`` on the sphere, and d'Alembert's zero force.

    Measured at 48 x 24 (any of the three angles): max |error| 0.024, on the row of
    triangles at the pole (one-sided differences there, first order); 0.011 elsewhere;
    area-weighted rms 0.0019, falling 4x per halving of the panels (second order); net
    force 0.0017 (per pi R^2), falling ~4x.  Tolerances: 0.03, 0.013, 0.0025, 0.0025 and
    a factor 3 for both rates.
    """
    alpha = math.radians(alpha_deg)
    v_inf = np.array([math.cos(alpha), 0.0, math.sin(alpha)])

    def errors(result) -> tuple[np.ndarray, float, float]:
        unit = result.centre / np.linalg.norm(result.centre, axis=0)
        exact = 1.0 - 2.25 * (1.0 - np.tensordot(v_inf, unit, axes=1) ** 2)
        err = result.cp(alpha) - exact
        rms = float(np.sqrt((err**2 * result.area).sum() / result.area.sum()))
        return err, rms, float(np.linalg.norm(result.force_coefficients(alpha)))

    coarse, fine = spheres[12], spheres[24]
    err, rms, force = errors(fine)
    _, rms_coarse, force_coarse = errors(coarse)
    assert np.abs(err).max() < 0.03
    assert np.abs(err[:, :-1]).max() < 0.013
    assert rms < 0.0025
    assert force < 0.0025
    assert rms_coarse / rms > 3.0
    assert force_coarse / force > 3.0


def test_sphere_panels_are_flat_and_kept(spheres):
    """The sphere's panels are planar: every self term is -1/2 to round-off, which holds
    only if the other panels' solid angles close the surface (sum -1/2)."""
    for result in spheres.values():
        assert result.self_fold < 1e-9
        assert result.n_dropped == 0


# ---- wings --------------------------------------------------------------------------------


def test_thin_limit_matches_the_vortex_lattice():
    """t/c = 2 % on the vehicle's planform: the lift slope within 3 % of the (converged,
    16 x 64) vortex lattice's at the same Mach number, and above it (thickness adds
    lift: 2-D factor 1 + 0.77 t/c = 1.015).  Measured at 96 x (16 + 4) panels: +2.6 %
    (pressures; the thin nose is the hardest case for the surface differences), +1.6 %
    (wake circulation); the aerodynamic centre within 0.01 MAC of the lattice's."""
    half = dataclasses.replace(HalfWing.equivalent(), thickness=(0.02,) * 4)
    panel = solve_wing(half, PanelGrid(96, 16, 4), mach=MACH)
    lattice = vlm.solve(equivalent_planform(), n_chord=16, n_span=64, mach=MACH)
    for value in (panel.cl_alpha, panel.cl_alpha_trefftz):
        assert 0.0 < _relative(value, lattice.cl_alpha) < 0.03
    assert panel.x_ac_mac == pytest.approx(lattice.x_ac_mac, abs=0.01)


def test_thickness_effect_matches_lifting_line_correction():
    """Unswept rectangular wing, A = 20, NACA 0012: the reference is the (thin) vortex
    lattice times the lifting-line ratio for the section slope ``2 pi kappa``,
    ``kappa = 1 + 0.77 t/c``, over ``2 pi`` (Glauert): 5.880 /rad, 8.2 % above the
    lattice's 5.433.  Measured at 64 x (16 + 4): -0.15 %; 98 % of the increment.
    Tolerances: 1.5 % (the low-order method's chordwise error at this density is about
    -1 %, and the 0.77 t/c rule is itself ~1 % below the converged 2-D potential-flow
    slope of the closed-trailing-edge section) and 80-120 % of the increment."""
    aspect, thickness = 20.0, 0.12
    half = HalfWing(
        semispan=0.5 * aspect,
        root_chord=1.0,
        tip_chord=1.0,
        tan_sweep=0.0,
        thickness_y=(0.0, 0.5 * aspect),
        thickness=(thickness, thickness),
        cap_width=0.25,
        mac=1.0,
    )
    panel = solve_wing(half, PanelGrid(64, 16, 4))
    thin = vlm.solve(vlm.Planform(aspect, 1.0, 1.0), n_chord=16, n_span=64).cl_alpha
    kappa = 1.0 + 0.77 * thickness
    ratio = (
        vlm.glauert_lifting_line(aspect, 1.0, a0=2.0 * math.pi * kappa).cl_alpha
        / vlm.glauert_lifting_line(aspect, 1.0).cl_alpha
    )
    reference = thin * ratio
    assert abs(_relative(panel.cl_alpha, reference)) < 0.015
    assert 0.8 < (panel.cl_alpha - thin) / (reference - thin) < 1.2
    assert panel.x_ac_mac == pytest.approx(0.25, abs=0.02)


@pytest.fixture(scope="module")
def vehicle_study():
    """The vehicle's thick wing at cruise Mach, 24 x (6 + 2) panels refined twice by 2."""
    return refinement_study(PanelGrid(24, 6, 2), levels=3, mach=MACH)


def test_refinement_converges_on_the_vehicle_wing(vehicle_study):
    """Three levels (192, 768, 3,072 panels).  Measured: pressure lift 4.818, 4.855,
    4.887 /rad and wake lift 4.726, 4.827, 4.880 /rad, both rising monotonically; the
    wake's observed order 0.94 (Richardson 4.937); the gap between the two falls 3.3x
    and 3.9x; x_ac moves by 0.0006 MAC.  Checks: monotone, wake order 0.6-1.4, the gap
    falling by more than 2.5x per level, the finest pressure value within 2 % of the
    wake's Richardson limit, x_ac settled to 0.003 MAC; and the thick wing lies between
    the thin lattice and the lattice times the 2-D root factor 1 + 0.77 (t/c)_root."""
    pressure = np.array([r.cl_alpha for r in vehicle_study])
    wake = np.array([r.cl_alpha_trefftz for r in vehicle_study])
    for values in (pressure, wake):
        steps = np.diff(values)
        assert (steps > 0.0).all() or (steps < 0.0).all()
    estimate = vlm.richardson(wake)
    assert 0.6 < estimate.order < 1.4
    gap = np.abs(pressure - wake)
    assert (gap[:-1] / gap[1:] > 2.5).all()
    assert abs(_relative(pressure[-1], estimate.extrapolated)) < 0.02
    x_ac = [r.x_ac_mac for r in vehicle_study]
    assert abs(x_ac[-1] - x_ac[-2]) < 0.003
    lattice = vlm.solve(equivalent_planform(), n_chord=16, n_span=64, mach=MACH).cl_alpha
    root_thickness = HalfWing.equivalent().thickness[0]
    assert lattice < pressure[-1] < lattice * (1.0 + 0.77 * root_thickness)
    assert lattice < estimate.extrapolated < lattice * (1.0 + 0.77 * root_thickness)


def test_span_loading_is_normalised(vehicle_study):
    """``c cl / (CL c_avg)`` averages to 1 over the span (strip widths as weights) and
    is positive everywhere and falls towards the tip."""
    result = vehicle_study[-1]
    nodes = wing_surface(grid=PanelGrid(24, 6, 2).refined(4))
    widths = np.diff(nodes[1, 0, :])
    semispan = nodes[1, 0, -1]
    assert (result.span_loading * widths).sum() / semispan == pytest.approx(1.0, rel=1e-12)
    assert (result.span_loading > 0.0).all()
    assert result.span_loading[-1] < 0.5 * result.span_loading[0]


# ---- degenerate panels, compressibility, geometry -------------------------------------------


def test_degenerate_panels_are_dropped():
    """A repeated tip station adds a row of zero-area panels: they are dropped and the
    solution is unchanged (their influence vanishes; the differences treat them as the
    grid's end)."""
    grid = PanelGrid(24, 6, 2)
    half = HalfWing.equivalent()
    nodes = wing_surface(half, grid)
    padded = np.concatenate([nodes, nodes[:, :, -1:]], axis=2)
    ref = ReferenceGeometry.from_half_wing(half)
    plain, dropped = solve(nodes, ref, mach=MACH), solve(padded, ref, mach=MACH)
    assert plain.n_dropped == 0
    assert dropped.n_dropped == grid.n_around
    assert dropped.n_panels == plain.n_panels
    assert dropped.cl_alpha == pytest.approx(plain.cl_alpha, rel=1e-10)
    assert dropped.x_ac == pytest.approx(plain.x_ac, rel=1e-10)
    np.testing.assert_allclose(dropped.cp_alpha[:, :-1], plain.cp_alpha, rtol=1e-8, atol=1e-10)
    assert np.isnan(dropped.cp_alpha[:, -1]).all()


def test_goethert_factor_close_to_the_lattice():
    """At M = 0.5 the lift slope rises by the lattice's Prandtl-Glauert-Goethert factor
    (1.087 for this planform) to within 2 %: the stretched thick wing is also thinner
    (beta t/c), which trims the thickness increment a little.  Measured: 1.0815 (-0.5 %)."""
    grid = PanelGrid(24, 6, 2)
    plan = equivalent_planform()
    factor_panel = solve_wing(grid=grid, mach=0.5).cl_alpha / solve_wing(grid=grid).cl_alpha
    factor_lattice = vlm.solve(plan, 8, 32, mach=0.5).cl_alpha / vlm.solve(plan, 8, 32).cl_alpha
    assert factor_panel > 1.0
    assert abs(_relative(factor_panel, factor_lattice)) < 0.02


def test_surface_is_the_euler_mesh_wall():
    """At :meth:`PanelGrid.cfd_level` the wing surface is the 3-D Euler mesh's wall ring,
    node for node (node ``ni`` repeats the trailing edge)."""
    mesh = build_mesh3d(Mesh3DSpec(level=2))
    wall = mesh.nodes[:, :, 0, : mesh.k_tip + 1]
    nodes = wing_surface(HalfWing.equivalent(), PanelGrid.cfd_level(2))
    np.testing.assert_array_equal(nodes[:, :-1], wall)
    np.testing.assert_array_equal(nodes[:, -1], nodes[:, 0])


def test_inward_normals_are_refused():
    """Reversing the direction around the section turns the normals inward: refused."""
    nodes = wing_surface(grid=PanelGrid(8, 2, 1))
    with pytest.raises(ValueError, match="point into the body"):
        PanelGeometry.from_nodes(nodes[:, ::-1])
