"""Identical pads integrated once (PadGroups)."""
from __future__ import annotations

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .layout import NL, PAD_COLUMNS, ROW_PADS, Model, index_map, packed, unpacked

__all__ = ["GROUP_TOLERANCE", "PadGroups"]

GROUP_TOLERANCE = 1e-6  # pads' states closer than this × the error scale are one group


@numba.njit(cache=True, inline="always", error_model="numpy")
def _rows_equal(a, k, r):
    """a[k] == a[r] everywhere, NaN equal to NaN (a: a C-contiguous per-pad array)."""
    rows = a.reshape((a.shape[0], -1))
    for c in range(rows.shape[1]):
        x, y = rows[k, c], rows[r, c]
        if x != y and not (x != x and y != y):
            return False
    return True


@numba.njit(cache=True, inline="always", error_model="numpy")
def _same_parameters(model, last_contact, k, r):
    """Pads k and r have equal per-pad fields of the model (every field of
    layout.PER_PAD_FIELDS) and equal last contact times."""
    return (_rows_equal(model.em_params, k, r) and _rows_equal(model.com_offset, k, r)
            and _rows_equal(model.contact_points, k, r) and _rows_equal(model.mass, k, r)
            and _rows_equal(model.generalized_mass, k, r) and _rows_equal(model.circuit, k, r)
            and _rows_equal(model.sequence, k, r) and _rows_equal(model.thermal, k, r)
            and _rows_equal(last_contact, k, r))


@numba.njit(cache=True, error_model="numpy")
def group_pads(packed_model, last_contact, y, atol, rtol, index, tolerance, group_of,
               representatives):
    """Pads k and r share a group when their per-pad fields of the model and their last
    contact times are equal (NaN equal to NaN) and their local states (y at ``index``, the
    layout's index_map) differ by at most tolerance × the smaller of their error scales
    (atol + rtol |y|) everywhere; the first pad of a group represents it. Returns the number
    of groups (see PadGroups)."""
    model = unpacked(packed_model)
    n = index.shape[0]
    count = 0
    for k in range(n):
        group_of[k] = -1
    for k in range(n):
        if group_of[k] >= 0:
            continue
        group_of[k] = count
        representatives[count] = k
        for r in range(k + 1, n):
            if group_of[r] >= 0:
                continue
            same = True
            for c in range(index.shape[1]):
                a, b = y[index[k, c]], y[index[r, c]]
                scale_a = atol[index[k, c]] + rtol * abs(a)
                scale_b = atol[index[r, c]] + rtol * abs(b)
                if not abs(a - b) <= tolerance * min(scale_a, scale_b):
                    same = False
                    break
            if same and _same_parameters(model, last_contact, k, r):
                group_of[r] = count
        count += 1
    return count


@numba.njit(cache=True, error_model="numpy")
def representatives_model(packed_model, representatives, group_of):
    """The model of the groups' representatives (the rows ``representatives`` of every
    per-pad field), with their multiplicities counted from ``group_of``, as a packed tuple."""
    m = unpacked(packed_model)
    multiplicity = np.zeros(representatives.shape[0])
    for k in range(group_of.shape[0]):
        multiplicity[group_of[k]] += 1.0
    reps = representatives
    return (m.em_code, m.em_params[reps], m.em_tables, m.com_offset[reps],
            m.contact_points[reps], m.mass[reps], m.gravity, m.generalized_mass[reps],
            m.circuit[reps], m.sequence[reps], m.friction_speed, m.friction_coefficient,
            m.profile_t, m.profile_v, m.thermal[reps], multiplicity, m.common_resistance_ohm,
            m.current_limit_A, m.contact_stiffness_N_per_m, m.contact_damping_N_s_per_m,
            m.servo_bandwidth_rad_s, m.lift_stiffness_N_per_m, m.lift_damping_N_s_per_m,
            m.profile_kind)


class PadGroups:
    """Identical pads integrated once. Pads in parallel with equal parameters (every
    per-pad field of the model, the sequence's actuator columns among them) and equal states
    stay equal: the only coupling, the common resistance, sees their sum. So each group of
    such pads is integrated as one entry of multiplicity m (the supply current, the losses,
    the field's work and the error norm count it m times) and expanded back afterwards: the
    cost of a segment scales with the number of distinct pads, not of pads.

    "Equal states" allows a difference of ``GROUP_TOLERANCE`` times the error-control scale
    (atol + rtol |y|) per state: identical pads settled by the stiff integrator differ by
    rounding, which the grouping removes; the integrator's own error per step is up to the
    whole scale. Pad 1 always represents group 0 (the load cell and the summary's pad-1
    columns)."""

    def __init__(self, model: Model, y: np.ndarray, atol: np.ndarray, rtol: float,
                 last_contact: np.ndarray, enabled: bool = True) -> None:
        n = model.mass.shape[0]
        if not enabled or n == 1:
            self.pads, self.count, self.active = n, n, False
            return
        index = index_map(n)
        group_of = np.empty(n, np.int64)
        representatives = np.empty(n, np.int64)
        count = group_pads(packed(model), np.ascontiguousarray(last_contact, float), y, atol,
                           float(rtol), index, GROUP_TOLERANCE, group_of, representatives)
        self.pads = n
        self.group_of = group_of
        self.representatives = representatives[:count]
        self.count = count
        self.active = self.count < n
        self._index = index
        self._reduced_index = index_map(self.count)

    def model(self, model: Model) -> tuple:
        """The model of the groups' representatives, with their multiplicities, packed
        (layout.packed)."""
        if not self.active:
            return packed(model)
        return representatives_model(packed(model), self.representatives, self.group_of)

    def reduce_state(self, y: np.ndarray) -> np.ndarray:
        if not self.active:
            return y
        reduced = np.empty(self.count * NL)
        reduced[self._reduced_index] = y[self._index[self.representatives]]
        return reduced

    def expand_state(self, reduced: np.ndarray, y: np.ndarray) -> None:
        """y (full, in place) <- every pad takes its group's state."""
        if self.active:
            y[self._index] = reduced[self._reduced_index[self.group_of]]

    def reduce_pads(self, values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(values[self.representatives]) if self.active else values

    def expand_pads(self, reduced: np.ndarray) -> np.ndarray:
        return reduced[self.group_of] if self.active else reduced

    def row_columns(self, thermal: bool) -> np.ndarray | None:
        """Full output row column -> reduced row column (None when not grouped)."""
        if not self.active:
            return None
        g = self.group_of
        per_pad = (ROW_PADS + PAD_COLUMNS * g[:, None] + np.arange(PAD_COLUMNS)).ravel()
        heat = (ROW_PADS + PAD_COLUMNS * self.count + g if thermal else np.zeros(0, int))
        return np.concatenate([np.arange(ROW_PADS), per_pad, heat])
