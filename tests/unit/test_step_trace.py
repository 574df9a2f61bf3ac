"""The lockstep step trace (benchmarks/trace_sitl.py): off by default, a window written once."""
import json

import pytest

import contract.step_trace as trace

pytestmark = pytest.mark.unit


def test_off_without_the_environment(monkeypatch):
    mod = trace
    monkeypatch.delenv(mod.ENV_STEPS, raising=False)
    monkeypatch.setenv(mod.ENV_DIR, "/nonexistent")
    assert mod.StepTrace.from_env("x") is None


@pytest.mark.parametrize("stride", [1, 5])
def test_window_kept_and_written_at_its_last_step(stride, monkeypatch, tmp_path):
    mod = trace
    monkeypatch.setenv(mod.ENV_STEPS, "10:20")
    monkeypatch.setenv(mod.ENV_DIR, str(tmp_path))
    tr = mod.StepTrace.from_env("proc", stride)
    for k in range(0, 30, stride):
        tr.add(k, 0.5 * k, 0.5 * k + 1e-4)
        if k < 20 - stride:
            assert not (tmp_path / "proc.json").exists()  # nothing written before the window's end
    rows = json.loads((tmp_path / "proc.json").read_text())
    assert [r[0] for r in rows] == list(range(10, 20, stride))  # exactly the window's steps
    assert rows[-1][1:] == pytest.approx([0.5 * rows[-1][0], 0.5 * rows[-1][0] + 1e-4], abs=1e-12)
