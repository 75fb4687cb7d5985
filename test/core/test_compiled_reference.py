"""The compiled integrator's outputs bit for bit against a stored reference: a digest of every
timeseries column and of the summary's results (times, peaks, detachments, phases, energy
balance, integrator statistics) for the default configuration (10 identical pads grouped,
with interpolated and with exact rows, and every pad integrated), one pad, the other compiled
models and pads split into groups by an override.

A change of the integrator's code that is meant to leave its arithmetic alone (a refactoring,
a faster call) must keep these digests. A change meant to alter the results (a model, a
tolerance, the shipped maps) rewrites the reference, on purpose and in the same commit:

    .venv/bin/python test/core/test_compiled_reference.py --write

The digests are of float64 bytes: they hold for the pinned numba/llvmlite/numpy and the same
CPU architecture, which the reference records; elsewhere the test is skipped rather than
failing on a last-bit difference of libm.
"""
from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

REFERENCE = Path(__file__).with_name("data") / "compiled_reference.json"
DURATION_S = 0.3  # contact, steady current, pull and the first detachment on the default rig

# name -> (configuration changes, exact rows)
CASES: dict[str, tuple[dict, bool]] = {
    "default_10_pads_grouped": ({}, False),
    "default_10_pads_exact_rows": ({}, True),
    "default_10_pads_every_pad": ({"simulation.group_identical_pads": False}, False),
    "default_1_pad": ({"pads.count": 1}, False),
    "magnetic_circuit_3_pads": ({"pads.count": 3, "electromagnetic.model": "magnetic_circuit"},
                                False),
    "lumped_3_pads": ({"pads.count": 3, "electromagnetic.model": "lumped"}, False),
    "table_3_pads": ({"pads.count": 3, "electromagnetic.model": "table"}, False),
    "magnetic_circuit_3_pads_two_groups": (
        {"pads.count": 3, "electromagnetic.model": "magnetic_circuit",
         "pads.overrides": [{"pad": 2, "resistance_ohm": 5.0}]}, False),
}
# The summary's results (not its descriptions of the configuration, paths or wall time).
SUMMARY_KEYS = ("sim_time_s", "steady_current_A", "peak_current_A", "t_peak_current_s",
                "detachments", "pad_detachments", "peak_load_cell_N", "t_peak_load_cell_s",
                "phases", "energy_balance", "integrator")


def _toolchain() -> dict[str, str]:
    import llvmlite
    import numba
    return {"machine": platform.machine(), "numba": numba.__version__,
            "llvmlite": llvmlite.__version__, "numpy": np.__version__}


def _exact(value):
    """JSON-able value with every float as its exact hexadecimal form."""
    if isinstance(value, dict):
        return {k: _exact(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_exact(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value).hex()
    if isinstance(value, np.integer):
        return int(value)
    return value


def _digests(name: str) -> dict[str, str]:
    from magbrake_sim import compiled, load_config, simulate
    changes, exact_rows = CASES[name]
    cfg = load_config(None)
    if changes:
        cfg = cfg.with_changes(**changes)
    compiled.EXACT_ROWS = exact_rows
    try:
        result = simulate(cfg, method="compiled", duration_s=DURATION_S)
    finally:
        compiled.EXACT_ROWS = False
    out = {column: hashlib.sha256(np.ascontiguousarray(values, np.float64).tobytes())
           .hexdigest() for column, values in result.timeseries.items()}
    summary = {key: _exact(result.summary[key]) for key in SUMMARY_KEYS}
    out["summary"] = hashlib.sha256(json.dumps(summary, sort_keys=True).encode()).hexdigest()
    return out


def _reference() -> dict:
    return json.loads(REFERENCE.read_text())


@pytest.mark.parametrize("name", list(CASES))
def test_compiled_outputs_are_the_reference_bit_for_bit(name):
    reference = _reference()
    if reference["toolchain"] != _toolchain():
        pytest.skip(f"reference recorded with {reference['toolchain']}, running {_toolchain()}")
    expected = reference["cases"][name]
    got = _digests(name)
    assert list(got) == list(expected), "columns differ"
    differing = [column for column in expected if got[column] != expected[column]]
    assert not differing, (f"{name}: not bitwise the reference in {differing} (if the change "
                           f"is meant to alter results: python {__file__} --write)")


def _write() -> None:
    REFERENCE.parent.mkdir(exist_ok=True)
    data = {"toolchain": _toolchain(), "duration_s": DURATION_S,
            "cases": {name: _digests(name) for name in CASES}}
    REFERENCE.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {REFERENCE}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit(f"usage: python {sys.argv[0]} --write")
    _write()
