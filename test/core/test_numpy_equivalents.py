"""Small compiled helpers written out in place of numpy calls (so that the compiled
right-hand side holds no reference counts, see compiled/rhs.py): they must be numpy's, bit for
bit."""
import numpy as np

from magbrake_sim.circuit import PROFILE_LINEAR, PROFILE_STEPS, profile_value
from magbrake_sim.tables import search_right


def test_search_right_is_numpys_searchsorted():
    rng = np.random.default_rng(3)
    for size in (1, 2, 7, 81):
        nodes = np.sort(rng.uniform(-1.0, 1.0, size))
        probes = np.concatenate([rng.uniform(-1.5, 1.5, 500), nodes, [-np.inf, np.inf, np.nan]])
        got = [search_right(nodes, x) for x in probes]
        assert got == list(np.searchsorted(nodes, probes, side="right"))
    repeated = np.array([0.0, 1.0, 1.0, 1.0, 2.0])
    assert search_right(repeated, 1.0) == 4


def test_linear_profile_is_numpys_interp():
    rng = np.random.default_rng(4)
    times = np.sort(rng.uniform(0.0, 1.0, 30))
    values = rng.normal(size=30)
    probes = np.concatenate([rng.uniform(-0.5, 1.5, 2000), times, [-np.inf, np.inf]])
    got = np.array([profile_value(PROFILE_LINEAR, times, values, t) for t in probes])
    np.testing.assert_array_equal(got, np.interp(probes, times, values))
    assert np.isnan(profile_value(PROFILE_LINEAR, times, values, np.nan))
    steps_t, steps_v = np.r_[-np.inf, times], np.r_[0.5, values]
    got = np.array([profile_value(PROFILE_STEPS, steps_t, steps_v, t) for t in probes])
    expected = steps_v[np.maximum(np.searchsorted(steps_t, probes, side="right") - 1, 0)]
    np.testing.assert_array_equal(got, expected)
