"""``slung sitl`` refuses what it would not honour, before anything starts, with the reason."""
from __future__ import annotations

import pytest

from ground_station import cli

pytestmark = pytest.mark.unit


def _refusals(*argv):
    return cli.sitl_refusals(cli.build_parser().parse_args(["sitl", *argv]))


def test_every_honoured_option_is_accepted():
    assert _refusals("--scenario", "tc1", "--seed", "3", "--speed", "2", "--serve", "--port-offset", "4",
                     "--profile", "--param", "MPC_USE_HTE=0", "--controller", "baseline") == []
    assert _refusals("--scenario", "tc2", "--realtime") == []


@pytest.mark.parametrize("argv, needle", [
    (("--nav", "oracle"), "--nav oracle --swing estimator: the SITL flies the vehicles' own estimates only"),
    (("--swing", "oracle"), "--nav ekf --swing oracle: the SITL flies the vehicles' own estimates only"),
    (("--realtime", "--speed", "3"), "--realtime and --speed 3: give one (--realtime is --speed 1)"),
])
def test_options_it_does_not_honour_are_refused(argv, needle):
    got = _refusals("--scenario", "tc1", *argv)
    assert len(got) == 1 and got[0].startswith(needle), got


def test_a_single_vehicle_scenario_is_refused_and_nothing_starts(tmp_path, capsys):
    out = tmp_path / "never"
    assert cli.main(["sitl", "--scenario", "single", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "slung sitl: --scenario single: a single-vehicle scenario" in err and "`slung run`" in err
    assert not out.exists()  # refused before the output folder, the world file or any process


def test_a_speed_out_of_the_world_files_range_names_the_field(tmp_path, capsys):
    assert cli.main(["sitl", "--scenario", "tc1", "--speed", "-1", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "field 'speed': -1.0 outside the allowed range [0.0, 1000.0]" in err
    assert not (tmp_path / "o" / "world.json").exists() and not (tmp_path / "o" / "pids.json").exists()


@pytest.mark.parametrize("offset, refused", [(0, False), (5808, False), (5809, True), (6000, True), (-1, True)])
def test_a_port_offset_past_the_last_port_is_refused_with_its_range(offset, refused):
    """The Zenoh block is the highest: 7450 + 10 x offset + 4 <= 65535 gives offset <= 5808
    (contract/ports.py); 6000 ended in an OverflowError traceback from bind()."""
    got = _refusals("--scenario", "tc1", "--port-offset", str(offset))
    assert bool(got) == refused
    if refused:
        assert "allowed 0 .. 5808" in got[0]
