"""Output rows (the columns of simulate's recorder, ROW_* and PAD_* in layout.py): exact rows
on the dense output, and rows whose loads come from a quadratic through three exact values."""
from __future__ import annotations

import numba

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..circuit import foldback, profile_value
from .layout import (
    EM_FORCE_Y,
    PAD_COLUMNS,
    PAD_CONTACT_FORCE,
    PAD_CURRENT,
    PAD_EM_FORCE,
    PAD_GAP,
    PAD_LOAD_CELL,
    ROW_GAP,
    ROW_LOAD_CELL,
    ROW_PADS,
    ROW_SUPPLY,
    ROW_T,
    ROW_VOLTAGE,
    VALUES,
)
from .rhs import loads
from .step import dense_weights

__all__ = ["contact_heights", "no_contact_switch", "row_values", "sample",
           "sample_interpolated"]

@numba.njit(cache=True, error_model="numpy", _nrt=False)
def sample(t, y, model, ws, row, thermal):
    """One output row at (t, y); returns (supply current, pad 1's load cell)."""
    supply = loads(t, y, model, ws)
    pose, emout, act, cforce = ws.pose, ws.em_out, ws.actuator, ws.contact_force
    n = pose.shape[0]
    row[ROW_T] = t
    row[ROW_VOLTAGE] = foldback(profile_value(model.profile_kind, model.profile_t, model.profile_v,
                                              t), supply, model.current_limit_A)[0]
    row[ROW_SUPPLY] = supply
    row[ROW_LOAD_CELL] = act[0]
    row[ROW_GAP] = pose[0, 1]
    for k in range(n):
        pad = ROW_PADS + PAD_COLUMNS * k
        row[pad + PAD_CURRENT] = y[k]
        row[pad + PAD_GAP] = pose[k, 1]
        row[pad + PAD_EM_FORCE] = emout[k, EM_FORCE_Y]
        row[pad + PAD_CONTACT_FORCE] = cforce[k, 1]
        row[pad + PAD_LOAD_CELL] = act[k]
        if thermal:
            row[ROW_PADS + PAD_COLUMNS * n + k] = y[n + k]
    return supply, act[0]

@numba.njit(cache=True, error_model="numpy", _nrt=False)
def row_values(ws, out):
    """The non-state per-pad row columns at the state ws describes: out (VALUES, n) = gap, EM
    force y, contact force y, actuator force (the order of PAD_GAP ... PAD_LOAD_CELL)."""
    for k in range(ws.pose.shape[0]):
        out[PAD_GAP - PAD_GAP, k] = ws.pose[k, 1]
        out[PAD_EM_FORCE - PAD_GAP, k] = ws.em_out[k, EM_FORCE_Y]
        out[PAD_CONTACT_FORCE - PAD_GAP, k] = ws.contact_force[k, 1]
        out[PAD_LOAD_CELL - PAD_GAP, k] = ws.actuator[k]

@numba.njit(cache=True, error_model="numpy", _nrt=False)
def contact_heights(ws, out):
    """Height of every contact point above the rail (negative: penetration), from ws."""
    for k in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[k, c] = ws.position[k, 1] + ws.arms[k, c, 1]

@numba.njit(cache=True, error_model="numpy", _nrt=False)
def no_contact_switch(h0, hm, h1, normal_mid):
    """Whether no contact point can touch or lift inside the step, given its heights at the
    step start, the dense output's midpoint and the end (the dense output is quadratic in
    time, so the heights are too, to the rotation's curvature) and the midpoint's normal
    forces: a point in contact at the midpoint must be penetrating throughout, one out of
    contact above the rail throughout (the caller checks the ends' contact flags)."""
    for k in range(h0.shape[0]):
        for c in range(h0.shape[1]):
            a, b, e = h0[k, c], hm[k, c], h1[k, c]
            lin = -3.0 * a + 4.0 * b - e
            quad = 2.0 * a - 4.0 * b + 2.0 * e
            extreme = b
            if quad != 0.0:
                s = -lin / (2.0 * quad)
                if 0.0 < s < 1.0:
                    extreme = a + s * (lin + s * quad)
            if normal_mid[k, c] > 0.0:
                if max(a, b, e, extreme) >= 0.0:
                    return False
            elif min(a, b, e, extreme) <= 0.0:
                return False
    return True

@numba.njit(cache=True, error_model="numpy", _nrt=False)
def sample_interpolated(t, s, y0, k1, k2, h, nodes, va, vb, vc, model, row, thermal):
    """One output row at t = t0 + s h without an EM or contact evaluation: currents and
    temperatures from the step's dense output (as sample), the row_values columns by the
    quadratic through their exact values va, vb, vc at the times ``nodes``."""
    n = va.shape[1]
    a, b = dense_weights(s)
    ta, tb, tc = nodes[0], nodes[1], nodes[2]
    la = (t - tb) * (t - tc) / ((ta - tb) * (ta - tc))
    lb = (t - ta) * (t - tc) / ((tb - ta) * (tb - tc))
    lc = (t - ta) * (t - tb) / ((tc - ta) * (tc - tb))
    multiplicity = model.multiplicity
    supply = 0.0
    for k in range(n):
        j = y0[k] + h * (a * k1[k] + b * k2[k])
        supply += multiplicity[k] * j
        pad = ROW_PADS + PAD_COLUMNS * k
        row[pad + PAD_CURRENT] = j
        for c in range(VALUES):
            row[pad + PAD_GAP + c] = la * va[c, k] + lb * vb[c, k] + lc * vc[c, k]
        if thermal:
            i = n + k
            row[ROW_PADS + PAD_COLUMNS * n + k] = y0[i] + h * (a * k1[i] + b * k2[i])
    row[ROW_T] = t
    row[ROW_VOLTAGE] = foldback(profile_value(model.profile_kind, model.profile_t, model.profile_v,
                                              t), supply, model.current_limit_A)[0]
    row[ROW_SUPPLY] = supply
    row[ROW_LOAD_CELL] = row[ROW_PADS + PAD_LOAD_CELL]
    row[ROW_GAP] = row[ROW_PADS + PAD_GAP]
    return supply, row[ROW_LOAD_CELL]

