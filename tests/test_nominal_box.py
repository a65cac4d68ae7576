"""The error bounds over the nominal's own box (offline.synthesis.nominal_box): the dual
weights bound the r part over any box, and the refined tightening is certified by LPs
solved afresh on its box, on the level-1 model."""

import numpy as np
import pytest

from offline.synthesis.nominal_box import nominal_box
from offline.synthesis.settings import ControlSettings
from offline.synthesis.tightening import (
    KernelStepper,
    RPartLP,
    closed_loop_responses,
    fluid_box_gain,
    fluid_state_box,
    r_part_box,
)
from rompc_core.bounds import ConstraintBounds
from rompc_core.fluid_kernel import fluid_kernel
from rompc_core.sparse_lu import grid_permutation
from rompc_core.vehicle import N_RIGID

SUB, H = 5, 0.01


def test_dual_weights_bound_the_lp_over_every_smaller_box():
    """``w . box`` is the weak-duality bound at the LP's own box and a valid bound at any
    other: at or above the LP optimum solved afresh there (simplex: the optimum)."""
    ad = np.array([[0.9, 0.1], [0.0, 0.8]])
    bd = np.array([[0.0], [0.1]])
    box = np.array([1.0, 2.0, 0.5])
    rng = np.random.default_rng(5)
    coeff = rng.standard_normal((8, 3))
    lp = RPartLP(ad, bd, box, 8, solver="simplex")
    bound, _, y = lp.maximise(coeff)
    w = lp.dual_weights(coeff, y)
    assert np.all(w >= 0.0) and w @ box == pytest.approx(bound, rel=1e-12)
    for _ in range(20):
        other = box * rng.uniform(0.05, 1.0, 3)
        optimum, _, _ = RPartLP(ad, bd, other, 8, solver="simplex").maximise(coeff)
        assert optimum <= w @ other * (1 + 1e-9) + 1e-12


def test_the_fluid_box_is_linear_in_the_boxes(rom_level1):
    g = rom_level1.gains
    z = np.array([500, 500, np.radians(10), 20, 5, np.radians(10)])
    u = np.array([100.0, 50.0])
    gain = fluid_box_gain(g.Ad, g.Bd)
    assert np.all(gain >= 0.0)
    for scale in (1.0, 0.3):
        np.testing.assert_allclose(
            gain @ np.concatenate([scale * z, u]),
            fluid_state_box(g.Ad, g.Bd, scale * z, u),
            rtol=1e-12,
        )


def test_the_refined_tightening_is_certified_on_its_box_and_no_row_is_worse(
    bundle_level1, rom_level1, cfd_level1
):
    """The bundle's tightening (default control.nominal_box_rounds) against LPs solved
    afresh: for every row and substep offset, the interior point's bound on the bundle's
    nominal box plus the omega part and the first term fits in original - tightened."""
    assert ControlSettings().nominal_box_rounds >= 1
    b, st, mesh = bundle_level1, rom_level1, cfd_level1.mesh
    rows = {r["name"]: r for r in b.meta["tightening"]["rows"]}
    names = list(rows)
    original = np.array([rows[n]["original"] for n in names])
    tightened = np.concatenate([b.z_tight, b.u_tight])
    over_original = np.array([rows[n]["tightened_over_original_boxes"] for n in names])
    assert np.all(tightened >= over_original - 1e-12 * original)
    gained = (tightened - over_original) / original
    print(f"\nnominal box: tightened sets grow by {np.round(100 * gained, 2)} % of the constraint")
    assert gained.sum() > 0.01  # it does something on this model
    box = np.asarray(b.meta["r_part_box"])
    # the bounds' box: the tightened sets, the positions at their burn-in relaxation
    relaxed = np.isin(np.arange(box.size), [names.index("dp_x"), names.index("dp_z")])
    burn_in = ConstraintBounds().burn_in_position
    # (tightened = original - (bound + slack): the box itself, to round-off)
    np.testing.assert_allclose(
        box, nominal_box(tightened, relaxed, np.full(8, burn_in)), rtol=1e-14, atol=0.0
    )
    rom, g = st.rom, st.gains
    tau = int(b.meta["tau"])
    kern = fluid_kernel(st.fom, H, grid_permutation(mesh.ni, mesh.nj), max_lags=SUB * tau)
    resp = closed_loop_responses(KernelStepper(kern), rom.Ar, rom.Br, rom.Cr, g.K, g.L, H, SUB, tau)
    _, r_box = r_part_box(g.Ad, g.Bd, box[:N_RIGID], box[N_RIGID:])
    # the rows the box moves most on this model (every row: 40 LPs, 19 s)
    for o, name in ((names.index(n), n) for n in ("dp_z_dot", "dtheta_dot", "dM_c")):
        lp = RPartLP(g.Ad, g.Bd, r_box, tau)
        room = original[o] - tightened[o] - rows[name]["omega_part"] - rows[name]["first_term"]
        for s in range(SUB):
            coeff = resp.c_r[s, ::-1, o, :]
            fresh, seq, _ = lp.maximise(coeff)
            # a nominal in the box (to the method's tolerance) whose error beat the room
            # would disprove the tightening; the fresh dual bound is the LP's own
            assert float(np.sum(coeff * seq)) <= room * (1 + 1e-9), (name, s)
            assert fresh <= room * (1 + 1e-6), (name, s, fresh, room)
        assert rows[name]["r_part"] <= room * (1 + 1e-9)
