"""A QGroundControl-style mission flown by the real SITL (issue 13): ``slung sitl --scenario tc2
--serve`` (simulator, two autopilots, two formation nodes; real UDP/TCP, real Zenoh), a plain
pymavlink ground station (sysid 255, compid 190, as QGC) that uploads TAKEOFF / WAYPOINT /
LOITER_TIME / RTL in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT to both vehicles, starts the mission and
sees MISSION_CURRENT and MISSION_ITEM_REACHED for every item from BOTH vehicles (vehicle 2
reports the formation's progress as vehicle 1 runs it); the capability refusals arrive as a
MISSION_ACK with the field's result and the reason in a STATUSTEXT. Then MAVProxy itself loads
mission_files/tc1.waypoints (its ``wp load``, home row included). Last, PX4's modes and a forced
disarm: AUTO.TAKEOFF climbs to MIS_TAKEOFF_ALT (55 m), POSCTL is refused, and a disarm in flight
is refused unless forced; forced, the rotors stop and the formation falls (there is no ground).

Geometry (tc2's start: the reference at 50 m above home): a DO_CHANGE_SPEED 1 m/s, TAKEOFF to
53 m where the formation is, a waypoint 4 m North, a 2 s loiter 4 m North-East of it, RTL with
RTL_RETURN_ALT 53 m and RTL_DESCEND_ALT 50 m (``--param``): home at 53 m, then down to 50 m.
Small moves at 1 m/s so that the 2 m acceptance radius (MIS_ACC_RAD) is met within seconds.
"""
import math
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from contract.mission_item import MissionItem
from ground_station.missions.mission_build import default_home, ned_to_item_position
from tests.integration.conftest import SitlRun, free_offset

pytestmark = pytest.mark.integration
MISSION_TYPE = mav.MAV_MISSION_TYPE_MISSION
ROOT = Path(__file__).resolve().parents[2]
PARAMS = ("RTL_RETURN_ALT=53", "RTL_DESCEND_ALT=50", "MIS_ACC_RAD=2", "MIS_TAKEOFF_ALT=55")


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    folder = tmp_path_factory.mktemp("missions")
    extra = ("--serve", "--signing", "off") + tuple(a for p in PARAMS for a in ("--param", p))
    run = SitlRun(Path("tc2"), folder / "serve", free_offset(), extra_cli=extra)
    try:
        run.wait_for(r"serving: ground stations on udp", 90.0, where="stderr")
        yield run
    finally:
        run.kill_all()


class Gcs:
    """udpin on the GCS port; vehicle i addressed at its PX4 SITL port 18570 + offset + i - 1."""

    def __init__(self, run):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{run.ports.gcs}", source_system=255,
                                               source_component=190, dialect="common")
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.addr = {s: ("127.0.0.1", run.ports.local(s - 1)) for s in (1, 2)}
        self.seen = []  # (wall s, sysid, type, seq) of MISSION_CURRENT / MISSION_ITEM_REACHED

    def send(self, sysid, msg):
        self.conn.port.sendto(msg.pack(self.conn.mav), self.addr[sysid])
        self.conn.mav.seq = (self.conn.mav.seq + 1) % 256

    def recv(self, sysid, types, timeout_s=5.0, cond=None):
        deadline = time.monotonic() + timeout_s
        types = [types] if isinstance(types, str) else list(types)
        while (left := deadline - time.monotonic()) > 0:
            m = self.conn.recv_match(type=types + ["MISSION_CURRENT", "MISSION_ITEM_REACHED"], blocking=True,
                                     timeout=left)
            if m is None:
                continue
            if m.get_type() in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
                self.seen.append((time.monotonic(), m.get_srcSystem(), m.get_type(), m.seq))
            if m.get_type() in types and m.get_srcSystem() == sysid and (cond is None or cond(m)):
                return m
        return None

    def upload(self, sysid, items):
        """Returns (MISSION_ACK, the STATUSTEXTs that came with it)."""
        self.send(sysid, mav.MAVLink_mission_count_message(sysid, 1, len(items), MISSION_TYPE))
        while True:
            m = self.recv(sysid, ["MISSION_REQUEST_INT", "MISSION_ACK"], 10.0)
            assert m is not None, f"vehicle {sysid}: no answer during the upload"
            if m.get_type() == "MISSION_ACK":
                texts = []
                while (t := self.recv(sysid, "STATUSTEXT", 0.5)) is not None:
                    texts.append(t.text)
                return m, texts
            it = items[m.seq]
            self.send(sysid, mav.MAVLink_mission_item_int_message(
                sysid, 1, it.seq, it.frame, it.command, int(it.seq == 0), it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.x, it.y, it.z, MISSION_TYPE))

    def command(self, sysid, command, *params):
        p = list(params) + [0.0] * (7 - len(params))
        self.send(sysid, mav.MAVLink_command_long_message(sysid, 1, command, 0, *p))
        ack = self.recv(sysid, "COMMAND_ACK", 5.0, cond=lambda m: m.command == command)
        assert ack is not None, f"vehicle {sysid}: no COMMAND_ACK for {command}"
        return ack.result


def qgc_mission(home):
    def at(n, e, h):
        return ned_to_item_position((n, e, -h), home)[:2]
    (x0, y0), (x1, y1), (x2, y2) = at(0, 0, 53), at(4, 0, 53), at(4, 4, 53)
    return [MissionItem(0, 2, 178, 1.0, 1.0, -1.0, 0.0),  # DO_CHANGE_SPEED 1 m/s (MAVSDK's speed_m_s)
            MissionItem(1, 6, 22, 0.0, 0.0, 0.0, math.nan, 0, 0, 53.0),  # TAKEOFF where it is
            MissionItem(2, 6, 16, 0.0, 0.0, 0.0, math.nan, x1, y1, 53.0),  # WAYPOINT, fly through
            MissionItem(3, 6, 19, 2.0, 0.0, 0.0, 0.0, x2, y2, 53.0),  # LOITER_TIME 2 s
            MissionItem(4, 2, 20)]  # RTL


def test_qgc_style_mission_reaches_every_item_on_both_vehicles(served):
    gcs = Gcs(served)
    try:
        for s in (1, 2):
            assert gcs.recv(s, "HEARTBEAT", 120.0) is not None, f"no HEARTBEAT from vehicle {s}"
        # a refused upload first (issue 12): the lat 0 / lon 0 waypoint, 5,100 km from home
        far = [MissionItem(0, 6, 16, 0.0, 0.0, 0.0, math.nan, 0, 0, 50.0)]
        ack, texts = gcs.upload(1, far)
        assert ack.type == mav.MAV_MISSION_INVALID_PARAM5_X
        assert any(t.startswith("Mission rejected: mission item 0 (NAV_WAYPOINT)") for t in texts), texts
        # MISSION_START with no mission: DENIED (issue 13)
        assert gcs.command(1, mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_DENIED
        items = qgc_mission(default_home())
        for s in (1, 2):
            ack, _ = gcs.upload(s, items)
            assert ack.type == mav.MAV_MISSION_ACCEPTED, f"vehicle {s}: {ack.type}"
        for s in (1, 2):
            assert gcs.command(s, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_ACCEPTED
            assert gcs.command(s, mav.MAV_CMD_MISSION_START, 0, 0) == mav.MAV_RESULT_ACCEPTED
        # every NAV item reached, on both vehicles, in order
        t0 = time.monotonic()
        while time.monotonic() - t0 < 240.0:
            reached = {s: [q for _, src, k, q in gcs.seen if src == s and k == "MISSION_ITEM_REACHED"] for s in (1, 2)}
            if all(r[-1:] == [4] for r in reached.values()):
                break
            gcs.recv(1, "HEARTBEAT", 1.0)
        reached = {s: [q for _, src, k, q in gcs.seen if src == s and k == "MISSION_ITEM_REACHED"] for s in (1, 2)}
        print(f"\nreached {reached} in {time.monotonic() - t0:.1f} s (wall)")
        for s in (1, 2):
            assert reached[s] == [1, 2, 3, 4], f"vehicle {s}: MISSION_ITEM_REACHED {reached[s]}"
            currents = {q for _, src, k, q in gcs.seen if src == s and k == "MISSION_CURRENT"}
            assert {1, 2, 3, 4} <= currents, f"vehicle {s}: MISSION_CURRENT {sorted(currents)}"
        # the formation ends its RTL at home at RTL_DESCEND_ALT (50 m): Agent 1's slot 5 m East
        pos = gcs.recv(1, "LOCAL_POSITION_NED", 5.0)
        assert pos is not None
        assert math.hypot(pos.x, pos.y - 5.0) < 3.0 and abs(-pos.z - 50.0) < 3.0, (pos.x, pos.y, pos.z)
        # disarm in flight: DENIED unless forced (PX4)
        assert gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == mav.MAV_RESULT_DENIED
        assert served.proc.poll() is None
        log = served.log("autopilot2")
        assert not re.search(r"Traceback", log), log[-2000:]
    finally:
        gcs.conn.close()


def test_mavproxy_wp_load_of_tc1_waypoints_is_accepted(served, tmp_path):
    """MAVProxy 1.8.75 (the real program, driven on its stdin as a user types): ``wp load
    mission_files/tc1.waypoints`` sends the 5 rows, home row first (MAVProxy numbers as
    ArduPilot), and gets MISSION_ACK ACCEPTED; ``wp list`` reads the 5 back. Its master is
    ``udpout`` to vehicle 1's port (PX4 SITL answers where a GCS is heard from): one udpin link
    on the GCS port carries both vehicles, and MAVProxy answers the last sender."""
    mission = ROOT / "mission_files" / "tc1.waypoints"
    proc = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{served.ports.local(0)}",
                             "--target-system=1", "--source-system=255", "--default-modules=wp,param",
                             f"--state-basedir={tmp_path}"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=str(tmp_path))
    lines = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()

    def wait(text, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(text in line for line in lines):
                return True
            time.sleep(0.1)
        return False

    try:
        assert wait("Detected vehicle 1", 60.0), "".join(lines[-20:])
        proc.stdin.write(f"wp load {mission}\n")
        proc.stdin.flush()
        assert wait("Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 30.0), "".join(lines[-20:])
        proc.stdin.write("wp list\n")
        proc.stdin.flush()
        assert wait("Saved 5 waypoints", 30.0), "".join(lines[-20:])
    finally:
        proc.kill()
        proc.wait(10)
    rows = [r.split("\t") for r in (tmp_path / "way.txt").read_text().splitlines()[1:]]
    sent = [r.split("\t") for r in mission.read_text().splitlines()[1:]]
    assert [(r[2], r[3]) for r in rows] == [(s[2], s[3]) for s in sent]  # frame, command of each row
    # positions back within pymavlink's "%f" (6 decimals: 5e-7 deg) plus one degE7 (MAVProxy
    # truncates deg * 1e7 when it sends), altitudes exact (float32 of 122 and 20)
    for r, s in zip(rows, sent):
        assert float(r[8]) == pytest.approx(float(s[8]), abs=6e-7) and float(r[10]) == pytest.approx(float(s[10]))
    assert re.search(r"mission of 5 items accepted from \(255, \d+\)", served.log("autopilot1"))


def test_modes_and_a_forced_disarm_as_px4(served):
    """AUTO.TAKEOFF (4/2): ACCEPTED, HEARTBEAT custom_mode 0x02040000 (px4_custom_mode.h), the
    formation climbs from 50 m to MIS_TAKEOFF_ALT 55 m; POSCTL (3/0) DENIED; HOLD on vehicle 2
    DENIED. Then COMPONENT_ARM_DISARM 0 with param2 21196 (forced) in flight: ACCEPTED, vehicle 1
    disarmed, its rotors stop (zero outputs) and it falls: down faster than 3 m/s within seconds
    (free fall would give 9.8 m/s each second, the cable and drag take some)."""
    gcs = Gcs(served)
    flag = float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    try:
        assert gcs.recv(1, "HEARTBEAT", 60.0) is not None
        assert gcs.command(1, mav.MAV_CMD_DO_SET_MODE, flag, 4.0, 2.0) == mav.MAV_RESULT_ACCEPTED
        hb = gcs.recv(1, "HEARTBEAT", 5.0, cond=lambda m: m.custom_mode == 0x02040000)
        assert hb is not None, "no HEARTBEAT in AUTO.TAKEOFF"
        pos = None
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            pos = gcs.recv(1, "LOCAL_POSITION_NED", 5.0)
            if pos is not None and abs(-pos.z - 55.0) < 1.0 and abs(pos.vz) < 0.2:
                break
        assert pos is not None and abs(-pos.z - 55.0) < 1.0, pos
        assert gcs.command(1, mav.MAV_CMD_DO_SET_MODE, flag, 3.0, 0.0) == mav.MAV_RESULT_DENIED
        assert gcs.command(2, mav.MAV_CMD_DO_SET_MODE, flag, 4.0, 3.0) == mav.MAV_RESULT_DENIED
        assert gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == mav.MAV_RESULT_DENIED
        assert gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0) == mav.MAV_RESULT_ACCEPTED
        hb = gcs.recv(1, "HEARTBEAT", 5.0, cond=lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None, "vehicle 1 still armed after a forced disarm"
        fall = gcs.recv(1, "LOCAL_POSITION_NED", 30.0, cond=lambda m: m.vz > 3.0)
        assert fall is not None, "vehicle 1 does not fall after a forced disarm"
        assert gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mav.MAV_RESULT_DENIED  # no in-air restart
        assert re.search(r"forced disarm in flight at t = [\d.]+ s: zero actuator outputs", served.log("autopilot1"))
    finally:
        gcs.conn.close()
