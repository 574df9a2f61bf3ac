"""The SITL's MAVLink side against outside ground stations (issue 5), on ONE ``slung sitl
--scenario tc2 --serve`` for the whole module (real processes, real UDP/TCP, real Zenoh).

The tests run in file order against that instance: a plain pymavlink ground station (written
here, doing the mission protocol by hand) uploads, starts and sees MISSION_ITEM_REACHED; mission
files in both formats go up and come back identical through ``slung gcs``; bad uploads get the
right NACK and leave the previous mission; garbage and malformed frames on every port are
dropped with a log line; a fault injected from the ground station is acknowledged and shows in
the plant's truth from the next step. The last test ends the instance with SIGINT (Ctrl-C) and
reads the truth the simulator wrote.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from ground_station.missions.mission_build import default_home, ned_to_item_position  # noqa: E402
from ground_station.missions.mission_io import Mission, MissionItem, read_mission, write_mission  # noqa: E402
from contract.param_encoding import decode  # noqa: E402
from tests.integration.conftest import SitlRun, free_offset  # noqa: E402

pytestmark = pytest.mark.integration

START_NED = (0.0, 0.0, -50.0)  # tc2's start reference (mission_files/tc2.json)
MISSION_TYPE = mav.MAV_MISSION_TYPE_MISSION
ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------- the shared instance
@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """``slung sitl --scenario tc2 --serve`` on a free offset, up and serving."""
    folder = tmp_path_factory.mktemp("serve")
    # unsigned: this module walks the protocols with a plain client; signing is tested against the
    # real links in test_gcs_link_hostile.py and end to end by every non-serve run (signing on)
    run = SitlRun(Path("tc2"), folder / "serve", free_offset(), extra_cli=("--serve", "--speed", "max", "--signing", "off"))
    try:
        run.wait_for(r"serving: ground stations on udp", 90.0, where="stderr")
        yield run
    finally:  # the last test stops it with SIGINT and checks that nothing is left; this is the net
        run.kill_all()


class PlainGcs:
    """A plain pymavlink ground station: ``udpin`` on the GCS port, sysid 255, compid 190; it
    addresses vehicle i at its PX4 SITL port 18570 + offset + i - 1."""

    def __init__(self, run: SitlRun):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{run.ports.gcs}", source_system=255,
                                               source_component=190, dialect="common")
        # two vehicles' telemetry at 4x real time fills Linux's default 208 KiB (~1 KiB a datagram)
        # in under a second of not reading: a reply arriving then would be dropped
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.addr = {s: ("127.0.0.1", run.ports.local(s - 1)) for s in (1, 2)}

    def send(self, sysid: int, msg) -> None:
        self.conn.port.sendto(msg.pack(self.conn.mav), self.addr[sysid])
        self.conn.mav.seq = (self.conn.mav.seq + 1) % 256

    def recv(self, sysid: int, types, timeout_s: float = 5.0, cond=None):
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            m = self.conn.recv_match(type=types, blocking=True, timeout=left)
            if m is not None and m.get_srcSystem() == sysid and (cond is None or cond(m)):
                return m
        return None

    def close(self) -> None:
        self.conn.close()

    # --- protocols by hand (mavlink.io services/mission.md, command.md, parameter.md) ---
    def upload(self, sysid: int, items, stop_after: int | None = None):
        """MISSION_COUNT, answer each MISSION_REQUEST_INT with MISSION_ITEM_INT; returns the
        MISSION_ACK (and the requests seen). ``stop_after``: answer only that many items."""
        self.send(sysid, mav.MAVLink_mission_count_message(sysid, 1, len(items), MISSION_TYPE))
        requests = []
        while True:
            m = self.recv(sysid, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 10.0)
            assert m is not None, f"vehicle {sysid}: no answer during the upload (requests {requests})"
            if m.get_type() == "MISSION_ACK":
                return m, requests
            requests.append(m.seq)
            if stop_after is not None and m.seq >= stop_after:
                continue  # a truncated upload: say nothing more
            it = items[m.seq]
            self.send(sysid, mav.MAVLink_mission_item_int_message(
                sysid, 1, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2, it.param3,
                it.param4, it.x, it.y, it.z, MISSION_TYPE))

    def download(self, sysid: int) -> list[MissionItem]:
        self.send(sysid, mav.MAVLink_mission_request_list_message(sysid, 1, MISSION_TYPE))
        cnt = self.recv(sysid, "MISSION_COUNT", 5.0)
        assert cnt is not None, f"vehicle {sysid}: no MISSION_COUNT"
        out = []
        for seq in range(cnt.count):
            self.send(sysid, mav.MAVLink_mission_request_int_message(sysid, 1, seq, MISSION_TYPE))
            m = self.recv(sysid, "MISSION_ITEM_INT", 5.0, cond=lambda m, s=seq: m.seq == s)
            assert m is not None, f"vehicle {sysid}: no MISSION_ITEM_INT {seq}"
            out.append(MissionItem(m.seq, m.frame, m.command, m.param1, m.param2, m.param3, m.param4, m.x, m.y,
                                   m.z, m.autocontinue))
        self.send(sysid, mav.MAVLink_mission_ack_message(sysid, 1, mav.MAV_MISSION_ACCEPTED, MISSION_TYPE))
        return out

    def command(self, sysid: int, command: int, *params) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(sysid, mav.MAVLink_command_long_message(sysid, 1, command, 0, *p))
        ack = self.recv(sysid, "COMMAND_ACK", 5.0, cond=lambda m: m.command == command)
        assert ack is not None, f"vehicle {sysid}: no COMMAND_ACK for {command}"
        return ack.result

    def drain(self) -> None:
        """Read and drop what is queued (old telemetry), so a reply is not behind it."""
        while self.conn.recv_match(blocking=False) is not None:
            pass

    def param_set(self, sysid: int, name: str, value: float) -> float:
        self.drain()
        self.send(sysid, mav.MAVLink_param_set_message(sysid, 1, name.encode(), value,
                                                       mav.MAV_PARAM_TYPE_REAL32))
        m = self.recv(sysid, "PARAM_VALUE", 5.0, cond=lambda m: m.param_id == name)
        assert m is not None, f"vehicle {sysid}: no PARAM_VALUE {name}"
        return decode(m.param_value, m.param_type)  # PX4's bytewise encoding of INT32 parameters


@pytest.fixture
def gcs(served):
    g = PlainGcs(served)
    try:
        for s in (1, 2):
            # 120 s: on a cold numba cache (CI) the first lockstep steps can still be slow
            assert g.recv(s, "HEARTBEAT", 120.0) is not None, f"no HEARTBEAT from vehicle {s}"
        yield g
    finally:
        g.close()


def start_mission(home):
    """Waypoint at tc2's start point (hold 1 s, radius 2 m: reached within ~1 s of simulated
    time while the formation holds there), payload 100 kg (unchanged), the same waypoint again."""
    x, y, z = ned_to_item_position(START_NED, home)
    return [MissionItem(0, 6, 16, 1.0, 2.0, 0.0, math.nan, x, y, z, 1),
            MissionItem(1, 2, 31010, 100.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 1),
            MissionItem(2, 6, 16, 1.0, 2.0, 0.0, math.nan, x, y, z, 1)]


# ---------------------------------------------------------------------- the tests
def test_serve_plain_pymavlink_gcs_uploads_starts_and_sees_item_reached(served, gcs):
    """Upload to both vehicles (ACK ACCEPTED), download back identical item by item, arm and
    MAV_CMD_MISSION_START (ACCEPTED), then MISSION_ITEM_REACHED 0 from vehicle 1 within 30 s."""
    items = start_mission(default_home())
    for s in (1, 2):
        ack, requests = gcs.upload(s, items)
        assert ack.type == mav.MAV_MISSION_ACCEPTED and requests == [0, 1, 2]
        assert gcs.download(s) == items
    for s in (1, 2):
        assert gcs.command(s, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED
        assert gcs.command(s, mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
    t0 = time.monotonic()
    reached = gcs.recv(1, "MISSION_ITEM_REACHED", 30.0, cond=lambda m: m.seq == 0)
    assert reached is not None, "no MISSION_ITEM_REACHED 0 within 30 s"
    print(f"\nMISSION_ITEM_REACHED 0 {time.monotonic() - t0:.1f} s (wall) after MISSION_START")
    hb = gcs.recv(1, "HEARTBEAT", 5.0)
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.parametrize("ext", [".plan", ".waypoints"])
def test_mission_file_roundtrip_both_formats(served, tmp_path, ext):
    """``slung gcs upload FILE`` then ``slung gcs download --out FILE2``: the same items (float32
    params incl. 4/3 -> 1.3333333 and NaN yaw, degE7 positions), and the same file text."""
    home = default_home()
    x, y, z = ned_to_item_position((10.0, -10.0, -50.0), home)
    items = [MissionItem(0, 2, 178, 1.0, 1.3333333, -1.0, 0.0, 0, 0, 0.0, 1),
             MissionItem(1, 6, 16, 5.0, 0.5, 0.0, math.nan, x, y, z, 1),
             MissionItem(2, 2, 31010, 125.0, 0.0, 0.0, 0.0, 0, 0, 0.0, 1),
             MissionItem(3, 6, 16, 2.5, 1.25, 0.0, 90.0, x + 1234, y - 5678, 42.125, 1)]
    src = write_mission(tmp_path / f"m{ext}", Mission(home, items))
    back = tmp_path / f"back{ext}"
    port = ["--gcs-port", str(served.ports.gcs), "--timeout", "120"]
    up = _slung("gcs", "upload", str(src), "--vehicle", "1", *port)
    assert up.returncode == 0 and "4 items uploaded (MAV_MISSION_ACCEPTED)" in up.stdout, up.stderr
    down = _slung("gcs", "download", "--vehicle", "1", "--out", str(back), *port)
    assert down.returncode == 0, down.stderr
    got = read_mission(back)
    assert len(got.items) == 4
    for a, b in zip(items, got.items):
        assert a == b, (a, b)
    assert back.read_text() == Path(src).read_text()


def _slung(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "ground_station.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=str(ROOT))


def test_bad_uploads_nack_and_keep_the_previous_mission(served, gcs):
    """Unknown command, out-of-range latitude, out-of-range payload mass: MISSION_ACK with
    MAV_MISSION_UNSUPPORTED / INVALID_PARAM5_X / INVALID_PARAM1 at that item, a STATUSTEXT and a
    log line; a truncated upload (3 announced, 1 sent): item 1 requested again 1 + 20 times
    (PX4's retry 0.25 s x 20) then OPERATION_CANCELLED. After each, the previous mission
    downloads unchanged and every process still runs."""
    before = gcs.download(1)
    assert len(before) == 4  # the .waypoints test's mission
    home = default_home()
    x, y, z = ned_to_item_position(START_NED, home)
    good = MissionItem(0, 6, 16, 1.0, 2.0, 0.0, math.nan, x, y, z, 1)
    cases = [
        ("unknown command", [good, MissionItem(1, 2, 999, 0, 0, 0, 0, 0, 0, 0.0, 1)],
         mav.MAV_MISSION_UNSUPPORTED, r"mission item 1: command 999 is not supported"),
        ("latitude 95 deg", [good, MissionItem(1, 2, 31010, 100.0),
                             _RawItem(2, 6, 16, 1.0, 2.0, 0.0, 0.0, 950000000, y, z, 1)],
         mav.MAV_MISSION_INVALID_PARAM5_X, r"mission item 2 \(NAV_WAYPOINT\): x latitude 950000000 degE7 outside"),
        ("payload 5000 kg", [good, MissionItem(1, 2, 31010, 5000.0)],
         mav.MAV_MISSION_INVALID_PARAM1, r"mission item 1 \(USER_1 payload mass\): param1 payload mass 5000.0 kg outside"),
    ]
    for what, items, result, log_re in cases:
        n_log = len(re.findall(log_re, served.log("autopilot1")))
        ack, requests = gcs.upload(1, items)
        assert ack.type == result, (what, ack.type)
        assert requests == list(range(len(items))), what
        text = gcs.recv(1, "STATUSTEXT", 5.0, cond=lambda m: "Mission rejected" in m.text)
        assert text is not None, what
        _wait_log(served, "autopilot1", log_re, n_log + 1)
        assert gcs.download(1) == before, what
    # truncated upload
    n_retry_log = served.log("autopilot1").count("timed out waiting for item 1 of 3 after 20 retries")
    t0 = time.monotonic()
    ack, requests = gcs.upload(1, [good, good.with_seq(1), good.with_seq(2)], stop_after=1)
    assert ack.type == mav.MAV_MISSION_OPERATION_CANCELLED
    assert requests == [0] + [1] * 21, requests
    print(f"\ntruncated upload cancelled after {time.monotonic() - t0:.1f} s wall (5 s simulated)")
    _wait_log(served, "autopilot1", "timed out waiting for item 1 of 3 after 20 retries", n_retry_log + 1)
    assert gcs.download(1) == before
    assert served.proc.poll() is None and all(_alive(p) for p in served.pids().values())


class _RawItem(MissionItem):
    """A wire item that MissionItem's own checks would refuse (latitude > 90 deg)."""

    def __post_init__(self):
        pass


def _wait_log(run, name, pattern, n, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if len(re.findall(pattern, run.log(name))) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"{name}: fewer than {n} log lines {pattern!r}")


def _alive(pid):
    from tests.integration.conftest import pid_alive
    return pid_alive(pid)


def _frames():
    """Bad input for a MAVLink port: garbage, a good frame with its CRC flipped, a truncated
    frame, an unknown message id with a plausible header, a length byte past the datagram."""
    m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    good = mav.MAVLink_param_request_read_message(1, 1, b"SYS_FAILURE_EN", -1).pack(m)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    return {"garbage": bytes(np.random.default_rng(5).integers(0, 256, 300, dtype=np.uint8)),
            "bad crc": bad_crc, "truncated": good[: len(good) // 2],
            "unknown id": bytes([0xFD, 4, 0, 0, 7, 255, 190, 0x10, 0x27, 0x00, 1, 2, 3, 4, 0x55, 0xAA]),
            "length past end": bytes([0xFD, 200, 0, 0, 9, 255, 190, 0, 0, 0]) + b"\x01" * 20}


def test_garbage_and_malformed_frames_on_every_port(served, gcs):
    """Each bad datagram to each autopilot's UDP port is dropped with a log line (>= 1 per
    datagram); the simulator's HIL ports accept nobody else (connection refused: one autopilot
    per link); every Zenoh port closes a connection that sends garbage. Then every process still runs and
    both vehicles still answer PARAM_REQUEST_READ and stream telemetry with advancing time."""
    frames = _frames()
    for s in (1, 2):
        name = f"autopilot{s}"
        n0 = served.log(name).count("dropped")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
            for data in frames.values():
                u.sendto(data, ("127.0.0.1", served.ports.local(s - 1)))
        _wait_log(served, name, "dropped", n0 + len(frames))
    for i in (0, 1):  # a served HIL port takes nobody else: the simulator closes the connection
        with socket.create_connection(("127.0.0.1", served.ports.sim(i)), timeout=2.0) as c:
            c.settimeout(5.0)
            try:
                c.sendall(b"".join(frames.values()))
                closed = c.recv(4096) == b""  # closed, never answered
            except (BrokenPipeError, ConnectionResetError):
                closed = True
            except socket.timeout:
                closed = False
            assert closed, f"HIL port {served.ports.sim(i)} served a second client"
    for j in range(5):  # Zenoh refuses a peer that does not speak its handshake: it closes the connection
        with socket.create_connection(("127.0.0.1", served.ports.zenoh + j), timeout=5.0) as c:
            try:
                c.sendall(b"".join(frames.values()))
                while c.recv(4096):  # it may answer (a close message) before it closes
                    pass
                closed = True
            except (BrokenPipeError, ConnectionResetError):
                closed = True
            except socket.timeout:
                closed = False
            assert closed, f"zenoh port {served.ports.zenoh + j} kept a connection that sent garbage"
    time.sleep(1.0)
    assert served.proc.poll() is None and all(_alive(p) for p in served.pids().values())
    for s in (1, 2):
        t_a = gcs.recv(s, "LOCAL_POSITION_NED", 5.0).time_boot_ms
        assert gcs.param_set(s, "SYS_FAILURE_EN", 0.0) == 0.0
        t_b = gcs.recv(s, "LOCAL_POSITION_NED", 5.0, cond=lambda m: m.time_boot_ms > t_a + 200)
        assert t_b is not None, f"vehicle {s}: simulation time stopped after the garbage"


def test_fault_injection_acknowledged_and_in_plant_then_ctrl_c(served, gcs):
    """MAV_CMD_INJECT_FAILURE to vehicle 1: DENIED while SYS_FAILURE_EN = 0, DENIED for a loss of
    1.5; with SYS_FAILURE_EN = 1, motor 3 loses 30 %: ACCEPTED, the simulator applies it at step
    K (its log and summary) and the truth shows health1_3 = 1 before K and 0.7 from K, and rotor
    3's speed settling at 0.7 of its command (rotor lag tau = 0.05 s, truth.py; within 2 % after
    0.3 s). Then SIGINT to the group (Ctrl-C): serve mode ends with exit 0 and the outputs, no
    process left, no port bound."""
    assert gcs.param_set(1, "SYS_FAILURE_EN", 0.0) == 0.0
    fail = mav.MAV_CMD_INJECT_FAILURE
    assert gcs.command(1, fail, 101, 5, 3, 0.3, 0) == mav.MAV_RESULT_DENIED
    assert gcs.param_set(1, "SYS_FAILURE_EN", 1.0) == 1.0
    assert gcs.command(1, fail, 101, 5, 3, 1.5, 0) == mav.MAV_RESULT_DENIED
    assert gcs.command(1, fail, 101, 5, 3, 0.3, 0) == mav.MAV_RESULT_ACCEPTED
    m = None
    deadline = time.monotonic() + 5.0
    while m is None and time.monotonic() < deadline:
        m = re.search(r"fault: vehicle 1 motor 3 deliver 0\.7 of the command from step (\d+)", served.log("simulator"))
        time.sleep(0.05)
    assert m, served.log("simulator")[-2000:]
    k_fault = int(m.group(1))
    time.sleep(1.5)  # > 0.3 s simulated after the fault
    gcs.close()
    os.killpg(served.pgid, signal.SIGINT)
    assert served.wait(20.0) == 0, served.stderr()[-2000:]
    served.assert_clean()
    out = served.out
    assert (out / "indicators.json").exists() and (out / "timeseries.csv").exists()
    summary = json.loads((out / "sim" / "simulator_summary.json").read_text())
    assert any(e["step"] == k_fault and e["vehicle"] == 1 and "motor 3" in e["text"] for e in summary["events"])
    names = (out / "sim" / "truth.csv").read_text().split("\n", 1)[0].split(",")
    tr = np.loadtxt(out / "sim" / "truth.csv", delimiter=",", skiprows=1)
    c = {n: j for j, n in enumerate(names)}
    k, health = tr[:, c["k"]], tr[:, c["health1_3"]]
    assert np.all(health[k < k_fault] == 1.0)
    assert np.all(np.abs(health[k >= k_fault] - 0.7) < 1e-12)
    assert np.all(tr[:, c["health1_4"]] == 1.0)  # only motor 3
    settled = (k >= k_fault + 150) & (k <= k_fault + 400)  # 0.3..0.8 s after
    ratio = tr[settled, c["omega1_3"]] / tr[settled, c["omega_cmd1_3"]]
    before = (k < k_fault) & (k >= k_fault - 250)
    ratio_before = tr[before, c["omega1_3"]] / tr[before, c["omega_cmd1_3"]]
    print(f"\nrotor 3 speed / command: before {ratio_before.mean():.4f}, 0.3-0.8 s after {ratio.mean():.4f}")
    # the rotor follows its command through the 0.05 s lag (Section 4.1): single samples lag by up
    # to a few % while the command moves, the means over 0.5 s sit at the delivered fraction
    assert settled.sum() >= 40 and abs(ratio.mean() - 0.7) < 0.005 and np.all(np.abs(ratio - 0.7) < 0.05 * 0.7)
    assert abs(ratio_before.mean() - 1.0) < 0.005 and np.all(np.abs(ratio_before - 1.0) < 0.05)
