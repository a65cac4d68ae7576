"""Error bounds over the nominal's own box: the tightened sets as a certified fixed point.

The r part of the error bounds (paper IV.E; :mod:`offline.synthesis.tightening`) is the
worst error over nominal sequences in the *original* boxes ``|C^r x_bar| <= z``,
``|u_bar| <= u_max``. But the nominal the MPC flies never leaves the *tightened* sets:
the QP keeps ``C^r x_bar`` in ``z_bar`` at every substep and ``u_bar`` in ``u_bar_max``
(and X_f is inside them). The bound only has to hold over that smaller box, which in
turn depends on the bounds. A tightening ``t`` (the 8 tightened half-widths) is
certified when

    t_o + omega_o + first_o + r_o(p(t)) <= b_o      for every output o,        (*)

with ``p(t)`` the nominal's box (``t``, positions kept at their burn-in relaxation,
the fluid box from it) and ``r_o(p)`` any valid bound on the r part over nominals in
``p``. For multipliers ``y`` of an r-part LP, weak duality gives
``r_o(p) <= max_s w_{o,s} . p_full(p)`` for *every* box (``RPartLP.dual_weights``), and
the fluid box is linear in ``p`` (``fluid_box_gain``). So with ``a_{o,s} = w_head +
F^T w_fluid + w_input``, (*) is the linear system ``t_o + a_{o,s} . p(t) <= b_o -
omega_o - first_o``, all ``a >= 0``. The usual tightening ``t0 = b - bound(b)`` satisfies
it (``p(t0) <= b`` and ``r`` grows with the box), so the LP

    max sum_o t_o / b_o   subject to (*),   max(t0, 0) <= t <= b

does at least as well, in every row. Its solution is checked by evaluating (*) directly and any
row's excess (LP round-off) is taken off that row's ``t``; lowering a ``t`` only
lowers the other rows' ``r``. A round re-solves the 40 r-part LPs on the new box, for
multipliers that fit it, and solves the small LP again; the best certified ``t`` is
kept. The rows' r parts reported are then the bounds at ``p(t)``, and ``slack`` is
what (*) leaves over.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from scipy.optimize import linprog

from offline.synthesis.tightening import TighteningError, TighteningResult, fluid_box_gain

log = logging.getLogger(__name__)


def box_coefficients(result: TighteningResult, gain: np.ndarray, n_head: int) -> np.ndarray:
    """``a`` (outputs, offsets, n_head + m) >= 0: ``r_o <= max_s a[o, s] . (head, input box)``."""
    w = result.dual_weights
    n_tail = gain.shape[0]
    head, tail, inputs = (
        w[..., :n_head],
        w[..., n_head : n_head + n_tail],
        w[..., n_head + n_tail :],
    )
    return np.concatenate([head, inputs], axis=-1) + tail @ gain


def nominal_box(t: np.ndarray, relaxed: np.ndarray, relaxed_box: np.ndarray) -> np.ndarray:
    """``p(t)``: the tightened half-widths, the relaxed rows (positions) at their relaxation."""
    return np.where(relaxed, relaxed_box, t)


def certified_tightening(
    result: TighteningResult, coeff: np.ndarray, relaxed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(t, r)``: the LP's tightening (module docstring) with (*) enforced exactly, and
    the r-part bounds at ``p(t)``."""
    b = result.original
    rhs = b - result.omega_part - result.first_term
    relaxed_box = result.r_box
    n_out, offsets, _ = coeff.shape
    free = ~relaxed
    rows, ub = [], []
    for o in range(n_out):
        for s in range(offsets):
            row = np.where(free, coeff[o, s], 0.0)
            row[o] += 1.0
            rows.append(row)
            ub.append(rhs[o] - coeff[o, s][relaxed] @ relaxed_box[relaxed])
    res = linprog(
        -1.0 / b,
        A_ub=np.array(rows),
        b_ub=np.array(ub),
        # no row below its tightening over the original boxes (feasible: module docstring)
        bounds=list(zip(np.clip(result.tightened, 0.0, b), b, strict=True)),
        method="highs",
    )
    if res.status == 2:  # then b - bound(b) < 0 too: the bounds leave no room
        raise TighteningError(
            "error bounds leave no room: no tightening is certified over its own nominal "
            "box either (rows "
            + ", ".join(
                f"{name} {d:.4g} of {o:.4g}"
                for name, d, o in zip(result.names, result.difference, b, strict=True)
                if d >= o
            )
            + ")"
        )
    if res.status != 0:
        raise TighteningError(f"nominal box LP failed: {res.message}")
    t = np.minimum(np.asarray(res.x, dtype=float), b)
    r = np.max(coeff @ nominal_box(t, relaxed, relaxed_box), axis=1)
    t = np.minimum(t, rhs - r)  # (*) exactly; lowering t_o only lowers the other r's
    r = np.max(coeff @ nominal_box(t, relaxed, relaxed_box), axis=1)
    return t, r


def refine_tightening(
    result: TighteningResult,
    resolve: Callable[[np.ndarray, np.ndarray], TighteningResult],
    *,
    ad: np.ndarray,
    bd: np.ndarray,
    relaxed: np.ndarray,
    rounds: int,
) -> TighteningResult:
    """The tightening over the nominal's own box (module docstring), after ``rounds``
    rounds (0, or no gain: ``result`` unchanged). ``result``: the bounds over the
    original boxes, with their dual weights; ``relaxed`` (8,): the rows whose box stays
    ``result.r_box`` (the positions); ``resolve(head_box, input_box)``: the r-part LPs on
    another box (same responses)."""
    if rounds <= 0:
        return result
    n_head = result.r_box.size - bd.shape[1]
    gain = fluid_box_gain(ad, bd, n_head)

    def objective(t: np.ndarray) -> float:
        return float(np.sum(t / result.original))

    base = objective(result.tightened)
    best = None  # (objective, t, coefficients)
    current = result
    for k in range(1, rounds + 1):
        coeff = box_coefficients(current, gain, n_head)
        t, _ = certified_tightening(result, coeff, relaxed)
        obj = objective(t)
        log.info(
            "nominal box: round %d: sum of tightened / original %.4f (over the original "
            "boxes %.4f)", k, obj, base,
        )  # fmt: skip
        if obj > (base if best is None else best[0]):
            best = (obj, t, coeff)
        if k < rounds and best is not None:
            p = nominal_box(best[1], relaxed, result.r_box)
            current = resolve(p[:n_head], p[n_head:])
    if best is None:
        return result
    _, t, coeff = best
    p = nominal_box(t, relaxed, result.r_box)
    per_offset = coeff @ p
    r = per_offset.max(axis=1)
    slack = result.original - t - (result.omega_part + r + result.first_term)
    if np.any(slack < -1e-12 * result.original):
        raise TighteningError(f"nominal box: the tightening is not certified (slack {slack})")
    return replace(
        result,
        r_part=r,
        r_part_per_offset=per_offset,
        worst_offset=per_offset.argmax(axis=1),
        r_box=p,
        fluid_box=gain @ p,
        slack=np.maximum(slack, 0.0),
        tightened_over_original=result.tightened,
    )
