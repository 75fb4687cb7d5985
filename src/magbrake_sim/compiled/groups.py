"""Identical pads integrated once (PadGroups)."""
from __future__ import annotations

from typing import Any

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .layout import (
    NL,
    PAD_COLUMNS,
    PER_PAD_FIELDS,
    ROW_PADS,
    STATIC_PER_PAD_FIELDS,
    Model,
    index_map,
)

__all__ = ["GROUP_TOLERANCE", "PadGroups", "static_group_keys"]

GROUP_TOLERANCE = 1e-6  # pads' states closer than this × the error scale are one group


def static_group_keys(model: Model) -> np.ndarray:
    """The per-pad fields of the model that do not change during a run, one row per pad: the
    fixed part of PadGroups' keys."""
    n = model.mass.shape[0]
    return np.column_stack([np.reshape(getattr(model, f), (n, -1)).astype(float)
                            for f in STATIC_PER_PAD_FIELDS])


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def group_pads(keys, local, scale, tolerance, group_of, representatives):
    """Pads k and r share a group when keys[k] == keys[r] (NaN equal to NaN) and
    |local[k] - local[r]| <= tolerance × min(scale[k], scale[r]) everywhere; the first pad of a
    group represents it. Returns the number of groups (see PadGroups)."""
    n = keys.shape[0]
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
            for c in range(keys.shape[1]):
                a, b = keys[k, c], keys[r, c]
                if a != b and not (a != a and b != b):
                    same = False
                    break
            if same:
                for c in range(local.shape[1]):
                    bound = tolerance * min(scale[k, c], scale[r, c])
                    if not abs(local[k, c] - local[r, c]) <= bound:
                        same = False
                        break
            if same:
                group_of[r] = count
        count += 1
    return count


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
                 last_contact: np.ndarray, enabled: bool = True,
                 static_keys: np.ndarray | None = None) -> None:
        n = model.mass.shape[0]
        if not enabled or n == 1:
            self.pads, self.count, self.active = n, n, False
            return
        index = index_map(n)
        local = y[index]  # (n, NL)
        scale = atol[index] + rtol * np.abs(local)
        if static_keys is None:
            static_keys = static_group_keys(model)
        keys = np.column_stack((static_keys, model.sequence, last_contact))
        group_of = np.empty(n, np.int64)
        representatives = np.empty(n, np.int64)
        count = group_pads(np.ascontiguousarray(keys), np.ascontiguousarray(local),
                           np.ascontiguousarray(scale), GROUP_TOLERANCE, group_of,
                           representatives)
        self.pads = n
        self.group_of = group_of
        self.representatives = representatives[:count]
        self.count = count
        self.active = self.count < n
        self._index = index
        self._reduced_index = index_map(self.count)

    def model(self, model: Model) -> Model:
        """The model of the groups' representatives, with their multiplicities."""
        if not self.active:
            return model
        reps = self.representatives
        changes: dict[str, Any] = {f: np.ascontiguousarray(getattr(model, f)[reps])
                                   for f in PER_PAD_FIELDS}
        return model._replace(multiplicity=np.bincount(self.group_of, minlength=self.count)
                              .astype(float), **changes)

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
