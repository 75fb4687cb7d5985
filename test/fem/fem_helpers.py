"""Helpers of the FEM tests. A module of a unique name (not conftest), so that importing it
never picks another test folder's conftest."""
from __future__ import annotations

import numpy as np


def assert_models_agree_along(model, other, gaps_m, currents_A, rtol: float) -> None:
    """Evaluate two EM models of 10 identical pads along a path of gaps [m] and currents [A];
    ψ, L_inc, W', F_y and ∂ψ/∂y agree within ``rtol`` at every step."""
    pose = np.zeros((10, 6))
    for y, i in zip(gaps_m, currents_A, strict=True):
        pose[:, 1] = y
        a, b = model.evaluate(np.full(10, i), pose), other.evaluate(np.full(10, i), pose)
        for name in ("flux_linkage_Wb", "incremental_inductance_H", "coenergy_J"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=rtol)
        np.testing.assert_allclose(a.force_N[:, 1], b.force_N[:, 1], rtol=rtol)
        np.testing.assert_allclose(a.dflux_dpose[:, 1], b.dflux_dpose[:, 1], rtol=rtol)
