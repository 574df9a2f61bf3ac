"""``slung run`` and ``slung compare`` as a user types them: the console command in its own
process writes the outputs and prints the table, with the same numbers as the runner it wraps.

(Issue 11's review found ``slung run`` failing on an option only ``slung sitl`` has; no test
ran the command itself.)
"""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ground_station.inprocess.runner import run
from ground_station.scenario import load_scenario

from tests.integration.conftest import short_scenario

pytestmark = pytest.mark.integration

DURATION_S = 2.0  # s of tc1: hover start and the first 2 s of leg 1


@pytest.mark.parametrize("command", ["run", "compare"])
def test_cli_command_writes_the_runner_numbers(tmp_path, command):
    scen = short_scenario(tmp_path, "tc1", DURATION_S, f"tc1cli{command}")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "ground_station.cli", command, "--scenario", str(scen),
                        "--out", str(out)] + (["--controller", "l1"] if command == "run" else []),
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    ref = run(load_scenario(str(scen)), "l1", 1).indicators
    got = json.loads(((out / "l1") if command == "compare" else out).joinpath("indicators.json").read_text())
    for k in ("e_p_av", "e_p_max", "e_v_av", "E_prop"):
        assert got[k] == pytest.approx(ref[k], rel=1e-12), k  # same process code, same inputs: same numbers
    assert "e_p_av" in p.stdout  # the indicator table is printed
