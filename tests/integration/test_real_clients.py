"""The standard clients against ONE ``slung sitl --scenario tc1 --serve --signing off`` (issue 13):
real processes, real UDP, the real MAVSDK (C library, ``mavsdk`` 4.x) and MAVProxy.

The ground-station port is taken before the SITL starts (QGroundControl listens on 14550 from
the moment it opens): the SITL must start anyway and send there, as PX4 SITL does. That early
socket is then the QGroundControl stand-in: a pymavlink client that walks QGroundControl's
connection sequence (AUTOPILOT_VERSION, PROTOCOL_VERSION, the parameters, the mission,
HOME_POSITION) and checks each answer against PX4's. MAVSDK connects on the API ports
(14540 + i, MAVSDK's default ``udpin://:14540``), sees both vehicles, passes its standard health
wait and reads the version; MAVProxy (non-interactive) fetches the parameters. Signing is off:
unmodified clients have no key (signing is tested in test_gcs_link_hostile.py).
"""
from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from autopilot.protocols.message_requests import CAPABILITIES, MSG_ID_PROTOCOL_VERSION  # noqa: E402
from autopilot.protocols.param_server import INTEGER_PARAMS, ParamServer  # noqa: E402
from contract.param_encoding import decode  # noqa: E402
from ground_station.missions.mission_build import default_home  # noqa: E402
from tests.integration.conftest import SitlRun, free_offset  # noqa: E402

pytestmark = pytest.mark.integration

VEHICLES = (1, 2)
N_PARAMS = len(ParamServer().names)  # what the vehicle serves (param_server.TABLES)
# capabilities PX4 sets that this vehicle does not have: a client must not be told otherwise
NOT_CLAIMED = (mav.MAV_PROTOCOL_CAPABILITY_FTP | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
               | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
               | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
REQUIRED = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)


class EarlyGcs:
    """A UDP socket on the GCS port, bound before the SITL starts (as an open QGroundControl),
    speaking MAVLink 2 as sysid 255 / compid 190 to each vehicle's address (its packets' source)."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.addr: dict[int, tuple] = {}

    def recv(self, types=None, sysid=None, timeout_s: float = 5.0, cond=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.addr.setdefault(m.get_srcSystem(), addr)
                if (types is None or m.get_type() in types) and (sysid is None or m.get_srcSystem() == sysid) \
                        and (cond is None or cond(m)):
                    return m
        return None

    def drain(self) -> None:
        self.sock.settimeout(0.0)
        try:
            while True:
                self.sock.recvfrom(65535)
        except (BlockingIOError, socket.timeout):
            pass
        finally:
            self.sock.settimeout(0.05)

    def send(self, sysid: int, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr[sysid])
        self.mav.seq = (self.mav.seq + 1) % 256

    def command(self, sysid: int, command: int, *p, use_int: bool = False, want=None):
        """COMMAND_LONG (or COMMAND_INT) -> (COMMAND_ACK, the message named ``want`` or None),
        resent every 1.5 s up to 4 times without an ACK (QGroundControl's MavCommandQueue does
        the same: the loaded test machine may be slow to answer)."""
        p = [float(x) for x in p] + [0.0] * (7 - len(p))
        self.drain()
        if use_int:
            msg = mav.MAVLink_command_int_message(sysid, 1, 0, command, 0, 0, *p[:4], int(p[4]), int(p[5]), p[6])
        else:
            msg = mav.MAVLink_command_long_message(sysid, 1, command, 0, *p)
        ack = None
        for _ in range(4):
            self.send(sysid, msg)
            ack = self.recv(["COMMAND_ACK"], sysid, 1.5, cond=lambda m: m.command == command)
            if ack is not None:
                break
        return ack, (self.recv([want], sysid, 3.0) if want and ack is not None else None)

    def request(self, sysid: int, msg_id: int, name: str, use_int: bool = False):
        """MAV_CMD_REQUEST_MESSAGE -> (ack, message)."""
        return self.command(sysid, mav.MAV_CMD_REQUEST_MESSAGE, msg_id, use_int=use_int, want=name)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The GCS port taken first, then ``slung sitl --scenario tc1 --serve --signing off``."""
    folder = tmp_path_factory.mktemp("clients")
    offset = free_offset()
    from contract.ports import Ports
    early = EarlyGcs(Ports(offset).gcs)
    run = SitlRun(Path("tc1"), folder / "serve", offset, extra_cli=("--serve", "--signing", "off"))
    try:
        run.wait_for(r"serving: ground stations on udp", 120.0, where="stderr")
        yield run, early
    finally:
        early.close()
        run.kill_all()


def test_sitl_starts_while_a_ground_station_holds_the_gcs_port(served):
    """PX4 SITL only sends to 14550: a ground station already listening there is where the
    telemetry goes, not a reason to refuse to start (issue 13)."""
    run, early = served
    seen = set()
    deadline = time.monotonic() + 10.0
    while seen != set(VEHICLES) and time.monotonic() < deadline:
        m = early.recv(["HEARTBEAT"], timeout_s=1.0)
        if m is not None and m.autopilot == mav.MAV_AUTOPILOT_PX4:
            seen.add(m.get_srcSystem())
    assert seen == set(VEHICLES)
    assert "in use" not in run.stderr()


@pytest.mark.parametrize("sysid", VEHICLES)
def test_qgroundcontrol_connection_sequence(served, sysid):
    """What QGroundControl asks at connection (its InitialConnectStateMachine: AUTOPILOT_VERSION,
    PROTOCOL_VERSION, parameters, mission, then HOME_POSITION), each answered as PX4 answers."""
    _, g = served
    assert g.recv(["HEARTBEAT"], sysid, 5.0) is not None
    # 1. AUTOPILOT_VERSION by REQUEST_MESSAGE, then the legacy REQUEST_AUTOPILOT_CAPABILITIES
    ack, av = g.request(sysid, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and av is not None
    assert av.capabilities & REQUIRED == REQUIRED and av.capabilities & NOT_CLAIMED == 0
    assert av.capabilities == CAPABILITIES
    assert (av.flight_sw_version >> 24, (av.flight_sw_version >> 16) & 0xFF, (av.flight_sw_version >> 8) & 0xFF) \
        == (0, 1, 0)  # pyproject.toml's 0.1.0
    assert av.uid & 0xFF == sysid and av.uid >> 8 != 0  # one uid per vehicle
    ack, av2 = g.command(sysid, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, want="AUTOPILOT_VERSION")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and av2.capabilities == CAPABILITIES
    # 2. PROTOCOL_VERSION: MAVLink 2 (PX4: version 200, min 100, max 200)
    ack, pv = g.request(sysid, MSG_ID_PROTOCOL_VERSION, "PROTOCOL_VERSION")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
    # 3. every parameter once, PX4's types (INT32 bytewise for the integer ones)
    g.drain()
    g.send(sysid, mav.MAVLink_param_request_list_message(sysid, 1))
    got = {}
    deadline = time.monotonic() + 20.0
    while len(got) < N_PARAMS and time.monotonic() < deadline:
        m = g.recv(["PARAM_VALUE"], sysid, 1.0)
        if m is not None:
            assert m.param_count == N_PARAMS
            got[m.param_index] = m
    assert sorted(got) == list(range(N_PARAMS))
    by_name = {m.param_id: m for m in got.values()}
    assert {n for n, m in by_name.items() if m.param_type == mav.MAV_PARAM_TYPE_INT32} == set(INTEGER_PARAMS)
    assert decode(by_name["MIS_RETRY_MAX"].param_value, mav.MAV_PARAM_TYPE_INT32) == 20.0  # its default
    assert by_name["MC_ROLL_P"].param_type == mav.MAV_PARAM_TYPE_REAL32
    # 4. the mission (none uploaded: MISSION_COUNT 0, as PX4 with an empty mission)
    g.send(sysid, mav.MAVLink_mission_request_list_message(sysid, 1, mav.MAV_MISSION_TYPE_MISSION))
    count = g.recv(["MISSION_COUNT"], sysid, 3.0)
    assert count is not None and count.count == 0 and count.mission_type == mav.MAV_MISSION_TYPE_MISSION
    # 5. HOME_POSITION: the mission home (the shared NED origin), local position 0
    ack, home = g.request(sysid, mav.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
    h = default_home()
    assert ack.result == mav.MAV_RESULT_ACCEPTED
    assert (home.latitude, home.longitude) == (h.lat_e7, h.lon_e7) and abs(home.altitude - h.alt_m * 1000) <= 1
    assert (home.x, home.y, home.z) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("sysid", VEHICLES)
def test_px4_streams_and_requests(served, sysid):
    """The messages a ground station plots, with PX4's meanings; COMMAND_INT like COMMAND_LONG;
    GET_MESSAGE_INTERVAL and TIMESYNC answered; a message the vehicle cannot send is DENIED."""
    _, g = served
    gps = g.recv(["GPS_RAW_INT"], sysid, 3.0)
    h = default_home()
    assert gps.fix_type == mav.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible >= 8  # MAVSDK's global-position test
    assert abs(gps.lat - h.lat_e7) < 2000 and abs(gps.lon - h.lon_e7) < 3000  # within ~20 m of home (hover)
    ext = g.recv(["EXTENDED_SYS_STATE"], sysid, 3.0)
    assert ext.landed_state == mav.MAV_LANDED_STATE_IN_AIR  # the SITL starts hovering (no ground model)
    hud = g.recv(["VFR_HUD"], sysid, 3.0)
    assert abs(hud.alt - (h.alt_m + 20.0)) < 3.0 and 0 < hud.throttle < 100  # tc1 holds 20 m above home
    bat = g.recv(["BATTERY_STATUS"], sysid, 5.0)
    cells = list(bat.voltages) + [65535]
    pack_v = 1e-3 * sum(cells[:cells.index(65535)])  # the pack over the first fields, as PX4 splits it
    assert 24 * 3.6 <= pack_v <= 24 * 4.05 and bat.voltages[0] == 65534  # 24S pack (battery.py) > 65.5 V
    assert 50 < bat.current_battery * 1e-2 < 327 and 0 < bat.battery_remaining <= 100  # ~14 kW shaft power / ~90 V
    est = g.recv(["ESTIMATOR_STATUS"], sysid, 5.0)
    assert est.flags & mav.ESTIMATOR_POS_HORIZ_ABS and 0 < est.pos_horiz_accuracy < 5.0
    rates = [g.recv(["ATTITUDE"], sysid, 2.0) for _ in range(10)]
    spin = [max(abs(a.rollspeed), abs(a.pitchspeed), abs(a.yawspeed)) for a in rates]
    assert max(spin) > 0.0 and max(spin) < 0.5  # the estimated rates: noisy, small in hover, not 0
    # COMMAND_INT is handled as COMMAND_LONG (PX4's handle_message_command_both)
    ack, v = g.request(sysid, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION", use_int=True)
    assert ack.result == mav.MAV_RESULT_ACCEPTED and v is not None
    # GET_MESSAGE_INTERVAL -> MESSAGE_INTERVAL (us; -1 not streamed; 0 unknown), as PX4
    ack, mi = g.command(sysid, mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, want="MESSAGE_INTERVAL")
    assert ack.result == mav.MAV_RESULT_ACCEPTED and (mi.message_id, mi.interval_us) == (30, 100_000)
    assert g.command(sysid, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_HOME_POSITION, 1e6)[0].result \
        == mav.MAV_RESULT_ACCEPTED  # MAVSDK's way to ask for HOME_POSITION
    # TIMESYNC: tc1 = the vehicle's time [ns] (simulation time here), ts1 echoed
    g.drain()
    g.send(sysid, mav.MAVLink_timesync_message(0, 123456789))
    ts = g.recv(["TIMESYNC"], sysid, 3.0, cond=lambda m: m.ts1 == 123456789)
    t_ms = g.recv(["ATTITUDE"], sysid, 2.0).time_boot_ms
    assert ts is not None and abs(ts.tc1 * 1e-6 - t_ms) < 2000.0
    # a message it cannot send: DENIED with the reason
    ack, _ = g.command(sysid, mav.MAV_CMD_REQUEST_MESSAGE, 999)
    assert ack.result == mav.MAV_RESULT_DENIED


def test_mavsdk_discovers_both_vehicles_health_and_version(served):
    """MAVSDK (the C library) on the API ports: both vehicles, the standard health wait
    (is_global_position_ok and is_home_position_ok), info.get_version, a sensible battery."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.info import Info
    from mavsdk.plugins.telemetry import Telemetry
    run, _ = served
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        for i in range(2):
            assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{run.ports.api(i)}")) == 0  # SUCCESS
        deadline = time.monotonic() + 15.0
        while len(sdk.get_systems()) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        systems = {s.get_system_id(): s for s in sdk.get_systems()}
        assert sorted(systems) == list(VEHICLES)
        for sysid, system in systems.items():
            tel = Telemetry(system)
            deadline = time.monotonic() + 15.0
            while not ((h := tel.health()).is_global_position_ok and h.is_home_position_ok):
                assert time.monotonic() < deadline, f"vehicle {sysid}: MAVSDK health {h}"
                time.sleep(0.2)
            v = Info(system).get_version()
            assert (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch) == (0, 1, 0)
            home = tel.home()
            assert abs(home.latitude_deg - default_home().lat_e7 * 1e-7) < 1e-7
            assert tel.gps_info().num_satellites >= 8
    finally:
        sdk.destroy()


def test_mavproxy_fetches_the_parameters(served, tmp_path):
    """MAVProxy 1.8 non-interactive: ``param fetch`` gets every parameter (it tries FTP first,
    which this vehicle does not offer, and falls back to PARAM_REQUEST_LIST) and writes them."""
    run, _ = served
    cmd = [str(Path(sys.executable).with_name("mavproxy.py")), f"--master=udpin:127.0.0.1:{run.ports.api(1)}",
           "--non-interactive", "--cmd=param fetch", f"--state-basedir={tmp_path}", "--nowait"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    parm = tmp_path / "mav_2_1.parm"
    deadline = time.monotonic() + 60.0
    try:
        while not (parm.exists() and len(parm.read_text().splitlines()) >= N_PARAMS):
            assert time.monotonic() < deadline and proc.poll() is None, "MAVProxy wrote no complete parameter file"
            time.sleep(0.5)
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.communicate(timeout=20)
    values = dict(line.split()[:2] for line in parm.read_text().splitlines() if line.strip())
    assert len(values) == N_PARAMS
    assert float(values["MIS_RETRY_MAX"]) == 20.0  # an INT32 read bytewise, as MAVProxy reads PX4
    assert math.isclose(float(values["MC_ROLL_P"]), ParamServer().get("MC_ROLL_P"), rel_tol=1e-6)


def _param_set(g: EarlyGcs, sysid: int, name: str, value: float):
    """PARAM_SET until the PARAM_VALUE (resent every 1.5 s, 4 tries, as ground stations do)."""
    g.drain()
    for _ in range(4):
        g.send(sysid, mav.MAVLink_param_set_message(sysid, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
        pv = g.recv(["PARAM_VALUE"], sysid, 1.5, cond=lambda m: m.param_id == name)
        if pv is not None:
            return pv
    return None


def test_a_control_parameter_set_in_flight_changes_the_loop(served):
    """PARAM_SET of a control limit in flight acts at once (the loop changes: capping the thrust
    at 25 % of the rotors' maximum, below the ~33 % hover needs, sinks the vehicle); out of range
    it is refused with the old value echoed and a STATUSTEXT (PX4's behaviour for a refusal)."""
    run, g = served
    g.drain()
    p0 = g.recv(["LOCAL_POSITION_NED"], 1, 3.0)
    pv = _param_set(g, 1, "MPC_THR_MAX", 0.25)
    assert pv is not None and pv.param_value == pytest.approx(0.25, abs=1e-7)
    # 2 s of simulation time (the stamps; the loaded machine may run slower than real time)
    p1 = g.recv(["LOCAL_POSITION_NED"], 1, 60.0, cond=lambda m: m.time_boot_ms >= p0.time_boot_ms + 2000)
    z0, z1 = p0.z, p1.z
    default = ParamServer().get("MPC_THR_MAX")  # 0.9
    pv = _param_set(g, 1, "MPC_THR_MAX", default)  # back to the default before it falls further
    assert pv is not None and pv.param_value == pytest.approx(default, abs=1e-7)
    # (1177 N - 882 N) / ~120 kg ~ 2.4 m/s^2 down while the cap holds (less as the cable unloads):
    # ~4.9 m in 2 s without the cable; > 1 m with it
    assert z1 - z0 > 1.0, f"z {z0:.2f} -> {z1:.2f} m: the thrust cap did not act"
    pv = _param_set(g, 1, "MC_ROLLRATE_P", 40.0)  # a gain (default 45): echoed and applied (logged by the node)
    assert pv is not None and pv.param_value == 40.0
    run.wait_for(r"MC_ROLLRATE_P = 40: applied to the control chain", 5.0, where="autopilot1")
    g.drain()
    g.send(1, mav.MAVLink_param_set_message(1, 1, b"MPC_THR_MAX", 5.0, mav.MAV_PARAM_TYPE_REAL32))
    pv = g.recv(["PARAM_VALUE"], 1, 3.0, cond=lambda m: m.param_id == "MPC_THR_MAX")
    assert pv is not None and pv.param_value == pytest.approx(default, abs=1e-7)  # refused: the old value echoed
    text = g.recv(["STATUSTEXT"], 1, 3.0, cond=lambda m: "MPC_THR_MAX" in m.text)
    assert text is not None and "range" in text.text


FAULT_MOTOR = 2


def test_mavsdk_failure_plugin_injects_the_motor_fault(served):
    """MAVSDK's param plugin sets SYS_FAILURE_EN as PX4's INT32, and its failure plugin (NaN in
    the params it does not use) stops rotor 2 of vehicle 1: ACCEPTED, applied by the simulator
    (its log; the truth after the run, next test)."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.failure import Failure, FailureType, FailureUnit
    from mavsdk.plugins.param import Param
    run, _ = served
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{run.ports.api(0)}")) == 0
        deadline = time.monotonic() + 15.0
        while not sdk.get_systems() and time.monotonic() < deadline:
            time.sleep(0.2)
        system = sdk.get_systems()[0]
        param = Param(system)
        param.set_param_int("SYS_FAILURE_EN", 1)  # raises ParamError (e.g. WRONG_TYPE) unless accepted
        assert param.get_param_int("SYS_FAILURE_EN") == 1
        Failure(system).inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, FAULT_MOTOR)  # raises unless SUCCESS
    finally:
        sdk.destroy()
    m = run.wait_for(rf"fault: vehicle 1 motor {FAULT_MOTOR} deliver 0(\.0)? of the command from step (\d+)", 10.0)
    served_fault_step.append(int(m.group(2)))
    time.sleep(1.0)


served_fault_step: list[int] = []


def test_ctrl_c_ends_the_served_run(served):
    run, early = served
    early.close()  # the ground station goes too: then none of the run's ports may be left bound
    os.killpg(run.pgid, signal.SIGINT)
    assert run.wait(120.0) == 0
    run.assert_clean()
    if served_fault_step:  # the MAVSDK fault is in the plant's truth from its step on
        import numpy as np
        k_fault = served_fault_step[0]
        names = (run.out / "sim" / "truth.csv").read_text().split("\n", 1)[0].split(",")
        tr = np.loadtxt(run.out / "sim" / "truth.csv", delimiter=",", skiprows=1)
        c = {n: j for j, n in enumerate(names)}
        k, health = tr[:, c["k"]], tr[:, c[f"health1_{FAULT_MOTOR}"]]
        assert np.all(health[k < k_fault] == 1.0) and np.all(health[k >= k_fault] == 0.0)
        late = k >= k_fault + 150  # 0.3 s after: rotor lag 0.05 s (truth.py)
        assert late.sum() > 0 and np.all(tr[late, c[f"omega1_{FAULT_MOTOR}"]] < 0.01 * tr[late, c["omega1_1"]])
