"""A real GcsLink on loopback answers as PX4's mavlink module does (issue 13): every message it
streams can be requested (MAV_CMD_REQUEST_MESSAGE) and comes after an ACCEPTED ack, one it
cannot send is DENIED; the API socket is a second link with the same protocols; long
STATUSTEXTs, also the cores' refusals, go as MAVLink 2 chunks (common.xml STATUSTEXT id and
chunk_seq, 50 characters each)."""
from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.links.gcs_link import GcsLink
from autopilot.protocols.commands import CommandHandler
from autopilot.protocols.message_requests import MSG_ID_PROTOCOL_VERSION, STREAMS, VehicleStatus
from autopilot.protocols.mission_protocol import MissionProtocol
from autopilot.protocols.param_server import ParamServer

pytestmark = pytest.mark.integration
HOME = (math.radians(45.5026), math.radians(9.156), 122.0)
GPS = [455026000, 91560000, 122000, 30, 40, 0, 0, 0, 0, 0, 3, 14]  # HIL_GPS values (contract.hil.GPS_FIELDS)


class Peer:
    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True

    def send(self, msg, addr):
        self.sock.sendto(msg.pack(self.mav), addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def take(self) -> list:
        out = []
        try:
            while True:
                data, _ = self.sock.recvfrom(65535)
                out += [m for m in self.mav.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        except socket.timeout:
            return out


def status() -> VehicleStatus:
    battery = {"voltage_v": 95.0, "current_a": 180.0, "consumed_mah": 100.0, "consumed_wh": 9.0, "remaining": 0.99,
               "time_remaining_s": 800.0}
    return VehicleStatus(True, "HOLD", np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.array([0.01, -0.02, 0.0]),
                         hover_thrust={"hover_thrust": 0.33, "accel_innov": 0.0, "accel_innov_test_ratio": 0.1},
                         gps=(1000, GPS), battery=battery,
                         estimator={"initialised": True, "status": np.zeros(30), "variances": np.full(15, 0.04)})


@pytest.fixture
def link():
    gcs, api = Peer(), Peer()
    params, missions = ParamServer(), MissionProtocol()
    lk = GcsLink(0, 1, params, missions, CommandHandler(params, missions), bind=("127.0.0.1", 0),
                 gcs=gcs.sock.getsockname(), home=HOME, api=(("127.0.0.1", 0), api.sock.getsockname()))
    yield lk, gcs, api
    lk.close()
    gcs.sock.close()
    api.sock.close()


def ask(lk, peer, addr, command, *p):
    p = list(p) + [0.0] * (7 - len(p))
    peer.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p), addr)
    time.sleep(0.02)
    lk.poll(2_000_000)
    return peer.take()


def test_every_streamed_message_can_be_requested(link):
    lk, gcs, _ = link
    lk.send_telemetry(0, status())
    gcs.take()
    for msg_id, (name, _) in STREAMS.items():
        r = ask(lk, gcs, lk.address, mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
        acks = [m for m in r if m.get_type() == "COMMAND_ACK"]
        assert [a.result for a in acks] == [mavlink.MAV_RESULT_ACCEPTED], name
        assert name in [m.get_type() for m in r], name  # after the ACK (mavlink.io request-message)
        assert [m.get_type() for m in r].index("COMMAND_ACK") < [m.get_type() for m in r].index(name)
    r = ask(lk, gcs, lk.address, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CAMERA_INFORMATION)
    ack = next(m for m in r if m.get_type() == "COMMAND_ACK")
    texts = [m.text for m in r if m.get_type() == "STATUSTEXT"]
    assert ack.result == mavlink.MAV_RESULT_DENIED and any("not available" in t for t in texts)


def test_api_link_is_a_second_link_with_the_same_answers(link):
    lk, gcs, api = link
    lk.send_telemetry(0, status())
    assert {m.get_type() for m in api.take()} >= {"HEARTBEAT", "HOME_POSITION", "GPS_RAW_INT", "BATTERY_STATUS"}
    r = ask(lk, api, lk.api_address, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION)
    pv = [m for m in r if m.get_msgId() == MSG_ID_PROTOCOL_VERSION]
    assert [(m.version, m.min_version, m.max_version) for m in pv] == [(200, 100, 200)]  # PX4: MAVLink 2
    assert not [m for m in gcs.take() if m.get_type() == "COMMAND_ACK"]  # answered on the API link only


def test_long_statustexts_go_as_chunks(link):
    lk, gcs, _ = link
    gcs.take()
    text = "formation setpoint lost for more than one second: holding position on the vehicle's own"
    lk.statustext(mavlink.MAV_SEVERITY_WARNING, text)
    chunks = [m for m in gcs.take() if m.get_type() == "STATUSTEXT"]
    assert [c.chunk_seq for c in chunks] == [0, 1] and len({c.id for c in chunks}) == 1 and chunks[0].id > 0
    assert "".join(c.text for c in chunks) == text  # 87 characters: 50 + 37
    # a core's refusal longer than 50 characters, sent as a reply, is chunked the same way
    refusal = ask(lk, gcs, lk.address, mavlink.MAV_CMD_REQUEST_MESSAGE, 99_999)
    parts = [m for m in refusal if m.get_type() == "STATUSTEXT"]
    assert "".join(p.text for p in parts) == "request: message 99999 not available on this vehicle"
    assert len(parts) == 2 and parts[0].id == parts[1].id and [p.chunk_seq for p in parts] == [0, 1]


def test_message_interval_get_and_set(link):
    lk, gcs, _ = link
    lk.send_telemetry(0, status())
    gcs.take()
    r = ask(lk, gcs, lk.address, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HOME_POSITION, 200_000)
    assert next(m for m in r if m.get_type() == "COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
    r = ask(lk, gcs, lk.address, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert [(m.message_id, m.interval_us) for m in r if m.get_type() == "MESSAGE_INTERVAL"] == [(242, 200_000)]
    # REQUEST_MESSAGE of MESSAGE_INTERVAL with param2 = the id: the same answer (common.xml)
    r = ask(lk, gcs, lk.address, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert [(m.message_id, m.interval_us) for m in r if m.get_type() == "MESSAGE_INTERVAL"] == [(148, -1)]
    for k in range(2, 12):  # 1 s in 100 ms steps from t = 0.2 s: HOME_POSITION every 200 ms = 5
        lk.send_telemetry(k * 100_000, status())
    time.sleep(0.02)
    homes = sum(m.get_type() == "HOME_POSITION" for m in gcs.take())
    assert homes == 5
