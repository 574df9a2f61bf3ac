"""benchmarks/fault_sweep.py's table: per severity the means, and 'kept' = runs without an error
whose e_p_max stayed below KEEP_M (half of tc1's 10 m separation)."""
import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit
_SPEC = importlib.util.spec_from_file_location(
    "fault_sweep", Path(__file__).resolve().parents[2] / "benchmarks" / "fault_sweep.py")
fault_sweep = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(fault_sweep)


def _row(loss, ctrl, seed, e_max, e_av=1.0, error=""):
    return {"vary.fault.loss": loss, "controller": ctrl, "seed": seed, "e_p_max": e_max, "e_p_av": e_av,
            "error": error}


def test_keep_threshold_is_half_the_separation():
    assert fault_sweep.KEEP_M == pytest.approx(10.0 / 2.0, abs=0.0)  # tc1 formation_separation_ned_m [0, 10, 0]


def test_table_counts_kept_and_diverged_runs():
    rows = [_row(0.5, "baseline", 1, 4.0, 2.0), _row(0.5, "baseline", 2, 6.0, 4.0),
            _row(0.5, "l1", 1, 2.0), _row(0.5, "l1", 2, float("nan"), float("nan"), "diverged")]
    lines = fault_sweep.table(rows).splitlines()
    assert len(lines) == 3  # header, rule, one severity
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[0] == "50 %"
    assert cells[1].startswith("5 [")  # baseline e_p_max mean of 4 and 6 m, with its interval
    assert cells[2] == "2"  # l1: one run without an error, so no interval
    assert cells[3].startswith("3 [")  # baseline e_p_av mean of 2 and 4 m
    assert cells[5] == "1/2"  # baseline: 4 m kept, 6 m not (threshold 5 m)
    assert cells[6] == "1/2 (1 diverged)"  # l1: the diverged run is not kept
