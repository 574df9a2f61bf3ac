"""``slung sitl`` end to end as real processes (issue 6): the same numbers as ``slung run``, a
short scenario's outputs, and clean ends (normal, killed child, Ctrl-C): no orphans, no ports.

Every test starts ``python -m ground_station.cli sitl`` in its own session on a free port
offset (conftest.py) with a cut of tc1; the in-process runner (``ground_station.inprocess.runner.run``)
gives the reference numbers.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from ground_station.inprocess.runner import run
from ground_station.scenario import load_scenario
from ground_station.reports.timeseries import SLICES
from tests.integration.conftest import float_indicator_diffs

pytestmark = pytest.mark.integration

REL_TOL = 1e-9  # issue 6: the SITL's indicators equal the in-process runner's to 1e-9 relative
STARTUP_S = 60.0  # s, generous: the first start may compile or load numba caches on a busy machine
DURATION_S = 3.0  # s of tc1: hover start and the first 3 s of leg 1 (gust only from 5.5 s)


@pytest.mark.parametrize("base", ["tc1", "tc2"])
def test_scenario_end_to_end_equals_slung_run(sitl, tmp_path, base):
    """The whole of tc1 (50 s: gust, turbulence, the rotor fault injected over MAVLink at 28 s)
    and tc2 cut to 3 s with its first waypoint (the reference steps 10 m North at t = 0): exit
    0, no numba core compiled by a child, every output written, each indicator within 1e-9
    relative of the in-process runner (measured: 0 for both; the states are bit-identical), the
    logged time series equal to 1e-9, all five children gone and the ports free."""
    duration_s = 50.0 if base == "tc1" else DURATION_S
    if base == "tc1":
        scen = _scenario(tmp_path, duration_s, "tc1full")
    else:
        from tests.integration.conftest import short_scenario
        doc = json.loads((Path(__file__).resolve().parents[2] / "mission_files" / "tc2.json").read_text())
        ref = dict(doc["reference"], waypoints=doc["reference"]["waypoints"][:1])
        scen = short_scenario(tmp_path, "tc2", duration_s, "tc2cut", reference=ref)
    t_start = time.time()
    r = sitl(scen, f"{base}cut")
    code = r.wait(STARTUP_S + 60.0 + 5.0 * duration_s)
    wall = time.monotonic() - r.t0
    assert code == 0, r.stderr()[-3000:]
    r.assert_clean()
    # the children compiled nothing (the warm-up covers every core they call): a numba index
    # written during the run means a process stalled the lockstep for seconds compiling
    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    compiled = sorted(f.name for f in cache.rglob("*.nbi") if f.stat().st_mtime >= t_start)
    assert len(compiled) == 0, f"compiled during the run: {compiled}"
    out = r.out
    for f in ("indicators.json", "timeseries.csv", "timeseries_columns.txt", "events.txt", "setpoints.csv",
              "sim/truth.csv", "sim/simulator_summary.json", "fig7_errors.png"):
        assert (out / f).exists(), f
    # the run's trust (ground_station/sitl/trust.py) was on and the run still equals slung run:
    # signed ground-station links (the launcher's own GCS armed and started both vehicles),
    # the HIL token's handshake, Zenoh with credentials (every sample reached its peer)
    for i in (1, 2):
        assert "MAVLink signing on" in (out / "logs" / f"autopilot{i}.log").read_text()
    assert "(token accepted)" in (out / "logs" / "simulator.log").read_text()
    assert (out / "mavlink_signing.key").stat().st_mode & 0o777 == 0o600
    assert (out / "zenoh" / "zenoh_auth.json").stat().st_mode & 0o777 == 0o600
    sitl_ind = json.loads((out / "indicators.json").read_text())
    ref = run(load_scenario(str(scen)), "l1", 1)
    diffs = float_indicator_diffs(sitl_ind, ref.indicators)
    assert len(diffs) >= 9  # t_m, e_p_av, e_v_av, e_p_max, e_v_max, E_prop, two per-agent, power ratio, mean power
    worst = max(diffs, key=diffs.get)
    assert diffs[worst] <= REL_TOL, f"{worst}: sitl {sitl_ind[worst]!r} vs run {ref.indicators[worst]!r}"
    # the time series: one row per formation step (100 Hz), truth equal to the runner's to 1e-9 m
    ts = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert ts.shape[0] == round(duration_s * 100) + 1
    runner = ref.series.arrays()
    for col in ("r1", "r2", "v1", "v2", "r_l", "omega1", "r1_est", "a_sp2", "a_l1_2", "swing_est", "hover_thrust_1",
                "hte_ratio_2", "hte_innov_1"):
        assert np.max(np.abs(ts[:, SLICES[col]].reshape(runner[col].shape) - runner[col])) <= 1e-9, col
    summary = json.loads((out / "sim" / "simulator_summary.json").read_text())
    assert summary["steps"] == round(duration_s / 0.002) and summary["exit_code"] == 0
    # wall-time breakdown (printed with -s): start-up, lockstep loop, the rest (outputs, figures)
    print(f"\nSITL {duration_s} s of {base}: wall {wall:.1f} s = start-up {sitl_ind['startup_s']:.1f} s + lockstep "
          f"{summary['wall_s']:.1f} s ({summary['real_time_factor']:.2f}x real time, simulator CPU "
          f"{summary['cpu_us_per_step']:.0f} us/step) + rest; worst indicator {worst} {diffs[worst]:.1e}")


def _scenario(tmp_path, duration_s, name):
    from tests.integration.conftest import short_scenario
    return short_scenario(tmp_path, "tc1", duration_s, name)


def test_l1_share_cut_agent2_falls_back_and_recovers(sitl, tmp_path):
    """Formation node 1 withholds Agent 2's L1 share for 1.0 <= t < 2.5 s (--drop-share-window,
    simulation time). Node 2 logs the fallback at t = 1.00 s and the recovery at 2.50 s; its
    recorded setpoints are BASELINE exactly in the window and L1 outside it; Agent 1 stays L1;
    the formation stays together (separation error < 0.5 m, measured ~0.1 m; tc1's start hover
    error is ~0.3 m); the run still ends normally."""
    scen = _scenario(tmp_path, 4.0, "tc1cut4")
    env = {"SLUNG_SITL_EXTRA_ARGS": json.dumps({"formation1": ["--drop-share-window", "1.0", "2.5"]})}
    r = sitl(scen, "cut", env_extra=env)
    assert r.wait(STARTUP_S + 60.0) == 0, r.stderr()[-3000:]
    r.assert_clean()
    log2, log1 = r.log("formation2"), r.log("formation1")
    assert "L1 share withheld from t = 1.00 s" in log1 and "L1 share sent again from t = 2.50 s" in log1
    assert log2.count("L1 share missing") == 1 and "L1 share missing at t = 1.00 s" in log2
    assert log2.count("L1 share back") == 1 and "L1 share back at t = 2.50 s" in log2
    sp = np.loadtxt(r.out / "setpoints.csv", delimiter=",", skiprows=1)
    t, agent, mode = sp[:, 0], sp[:, 1].astype(int), sp[:, 2].astype(int)
    a2 = agent == 2
    assert a2.sum() == 401 and (agent == 1).sum() == 401  # every stamp 0..4 s recorded for both agents
    cut = a2 & (t >= 1.0 - 1e-9) & (t < 2.5 - 1e-9)
    assert cut.sum() == 150 and np.all(mode[cut] == 1)  # MODE_BASELINE (autopilot/protocols/messages.py)
    assert np.all(mode[a2 & ~cut] == 0) and np.all(mode[agent == 1] == 0)  # MODE_L1
    l1_2 = sp[:, 6:9]
    assert np.all(l1_2[cut] == 0.0)  # no L1 part while flying the baseline alone
    assert np.max(np.linalg.norm(l1_2[a2 & (t > 2.6)], axis=1)) > 0.0  # the share is used again
    ts = np.loadtxt(r.out / "timeseries.csv", delimiter=",", skiprows=1)
    r1, r2 = ts[:, SLICES["r1"]], ts[:, SLICES["r2"]]
    sep_err = np.linalg.norm(r1 - r2 - np.array([0.0, 10.0, 0.0]), axis=1)  # gamma_bar of tc1
    print(f"\nL1 share cut 1.0-2.5 s: max separation error {sep_err.max():.3f} m")
    assert sep_err.max() < 0.5


@pytest.mark.parametrize("victim,signame", [("autopilot2", "SIGKILL"), ("simulator", "SIGKILL"),
                                            ("simulator", "SIGTERM")])
def test_child_killed_mid_run_ends_the_command(sitl, tmp_path, victim, signame):
    """A child killed while the lockstep runs: ``slung sitl`` ends within 15 s with exit 2 and a
    message naming that child and the signal, not a child that only lost its link to it (a
    simulator stopped by SIGTERM ends cleanly itself: "stopped early ... stopped by SIGTERM");
    no orphans, no bound ports. (A killed formation node is a flight event instead: its vehicle
    holds position and the run ends degraded, test_sitl_faults.py.)"""
    scen = _scenario(tmp_path, 60.0, f"kill{victim}")
    r = sitl(scen, f"kill_{victim}_{signame}")
    r.wait_for(r"lockstep running", STARTUP_S)
    time.sleep(0.5)
    pid = r.pids()[victim]
    t_kill = time.monotonic()
    os.kill(pid, getattr(signal, signame))
    code = r.wait(20.0)
    t_end = time.monotonic() - t_kill
    err = r.stderr()
    r.assert_clean()
    assert code == 2, err[-2000:]
    if signame == "SIGKILL":
        assert f"process {victim} died (killed by SIGKILL)" in err, err[-2000:]
    else:
        assert "the simulator stopped early at t = " in err and "stopped by SIGTERM" in err, err[-2000:]
    assert "Traceback" not in err
    print(f"\n{victim} {signame}: command ended {t_end:.2f} s later: {err.strip().splitlines()[-1]}")
    assert t_end < 15.0


@pytest.mark.parametrize("target", ["group", "launcher"])
def test_ctrl_c_stops_everything(sitl, tmp_path, target):
    """SIGINT to the whole process group (a terminal's Ctrl-C) or to the launcher alone, while
    the lockstep runs and after garbage was sent to the ground-station and Zenoh ports: exit 2
    with "interrupted" within 15 s, no orphans, no bound ports."""
    scen = _scenario(tmp_path, 60.0, f"int{target}")
    r = sitl(scen, f"int_{target}")
    r.wait_for(r"lockstep running", STARTUP_S)
    p = r.ports
    junk = bytes(range(256)) + b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00"  # garbage, then a cut MAVLink 2 header
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        u.sendto(junk, ("127.0.0.1", p.gcs))
    for j in range(5):
        with socket.create_connection(("127.0.0.1", p.zenoh + j), timeout=2.0) as c:
            try:
                c.sendall(junk)
            except (BrokenPipeError, ConnectionResetError):
                pass  # Zenoh closed it: what it should do with a peer that does not speak its protocol
    time.sleep(1.0)
    assert r.proc.poll() is None and not [n for n, q in r.pids().items() if not _alive(q)]
    t0 = time.monotonic()
    if target == "group":
        os.killpg(r.pgid, signal.SIGINT)
    else:
        os.kill(r.proc.pid, signal.SIGINT)
    code = r.wait(20.0)
    assert time.monotonic() - t0 < 15.0
    err = r.stderr()
    assert code == 2 and "interrupted by SIGINT or SIGTERM: all 5 processes stopped" in err, err[-2000:]
    assert "Traceback" not in err
    r.assert_clean()


def _alive(pid):
    from tests.integration.conftest import pid_alive
    return pid_alive(pid)


def test_port_offset_in_use_is_refused(sitl, tmp_path):
    """An offset whose ports are taken: exit 2 at once naming the port, no child started."""
    scen = _scenario(tmp_path, 1.0, "busy")
    from tests.integration.conftest import free_offset
    from contract.ports import Ports
    import subprocess
    import sys
    off = free_offset()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as hold:
        hold.bind(("127.0.0.1", Ports(off).local(1)))
        t0 = time.monotonic()
        res = subprocess.run([sys.executable, "-m", "ground_station.cli", "sitl", "--scenario", str(scen),
                              "--out", str(tmp_path / "busy"), "--port-offset", str(off)],
                             capture_output=True, text=True, timeout=60)
        assert time.monotonic() - t0 < 30.0
    assert res.returncode == 2
    assert f"in use: udp 127.0.0.1:{Ports(off).local(1)}" in res.stderr
    assert not (tmp_path / "busy" / "pids.json").exists()


EVENT_MASS_KG = 150.3  # kg: not a float32 value (150.3f = 150.30000305...), so a missed conversion shows


def test_payload_mass_event_gives_the_same_plant_in_run_and_sitl(sitl, tmp_path):
    """One waypoint at the start (Agent 1 is in its slot from t = 0: reached at once), held 0.5 s,
    then the mission's MAV_CMD_USER_1 item with param1 = 150.3 kg; 3 s in all (fixed stop). The
    plant's payload mass as each run records it (``payload_mass`` of timeseries.csv: the runner's
    plant, the SITL simulator's truth log) is the scenario's 100 kg until the event and then
    exactly 150.3 kg in both: the item's float32 param1 becomes the same mass on both sides
    (``contract.hil.payload_mass_kg``: its shortest decimal), applied at the same step."""
    from tests.integration.conftest import short_scenario
    ref = {"type": "waypoints", "acceptance_radius_m": 2.0, "hold_s": 0.5, "timeout_s": 60.0,
           "waypoints": [{"ned_m": [0.0, 0.0, -50.0], "payload_mass_kg": EVENT_MASS_KG}]}  # tc2's start reference
    scen = short_scenario(tmp_path, "tc2", DURATION_S, "mass150p3", reference=ref, stop="fixed")
    r = sitl(scen, "mass")
    assert r.wait(STARTUP_S + 60.0 + 5.0 * DURATION_S) == 0, r.stderr()[-3000:]
    r.assert_clean()
    ts = np.loadtxt(r.out / "timeseries.csv", delimiter=",", skiprows=1)
    sitl_mass = ts[:, SLICES["payload_mass"]].ravel()
    res = run(load_scenario(str(scen)), "l1", 1)
    run_mass = res.series.arrays()["payload_mass"].ravel()
    assert [e for e in res.events if "payload mass" in e[1]], res.events  # the mission's event fired in the run
    assert sitl_mass.shape == run_mass.shape == (round(DURATION_S * 100) + 1,)
    assert np.array_equal(sitl_mass, run_mass)  # the same plant mass at every step
    assert sitl_mass[0] == 100.0 and sitl_mass[-1] == EVENT_MASS_KG  # tc2's start mass, then the event's
    changed = int(np.argmax(sitl_mass != 100.0))
    t = ts[:, SLICES["t"]].ravel()
    assert 0.5 <= t[changed] <= 1.0, t[changed]  # after the 0.5 s hold
    assert np.all(sitl_mass[changed:] == EVENT_MASS_KG)
    print(f"\npayload-mass event: {EVENT_MASS_KG} kg from t = {t[changed]:.2f} s in both runs")
