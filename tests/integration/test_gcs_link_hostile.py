"""Hostile input on a real GcsLink (issue 12): MAVLink 2 signing, truthful ACKs within one
poll, duplicate uploaders, floods. Real UDP sockets on loopback and real MAVLink 2 frames (pymavlink
packs and signs them); the test drives the link's simulation time and plays the senders. No mocks.
"""
import math
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.links.gcs_link import (DATAGRAM_MAX_BYTES, LOG_FIRST, POLL_MAX_DATAGRAMS, POLL_MAX_FRAMES, GcsLink,
                                      VehicleStatus)
from autopilot.mission.executor import items_from_local
from autopilot.protocols.commands import CommandHandler, InjectFailure
from autopilot.protocols.mission_protocol import MissionProtocol, item_to_msg
from autopilot.protocols.param_server import ParamServer
from contract.signing import LinkSigning

pytestmark = pytest.mark.integration

HOME = (math.radians(45.5026), math.radians(9.1560), 122.0)  # simulator/plant/truth.py home
KEY = bytes(range(1, 33))  # a test key (32 bytes)
OTHER_KEY = bytes(range(101, 133))
ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED


class Peer:
    """A ground station's UDP socket and MAVLink 2 codec (sysid/compid 255/190 unless told);
    ``key``: signs what it sends (link id ``link_id``) and checks what it receives."""

    def __init__(self, vehicle_addr, key=None, link_id=1, sysid=255, compid=190):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.addr = self.sock.getsockname()
        self.vehicle = vehicle_addr
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.signing = None
        if key is not None:
            self.signing = LinkSigning(key, link_id, time.time)
            self.signing.attach(self.mav)

    def frame(self, msg) -> bytes:
        if self.signing is not None:
            self.signing.tick()
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg) -> bytes:
        buf = self.frame(msg)
        self.sock.sendto(buf, self.vehicle)
        return buf

    def receive(self, timeout_s=0.3) -> list:
        out = []
        self.sock.settimeout(timeout_s)
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (socket.timeout, BlockingIOError):
                return out
            parser = self.signing.parser() if self.signing is not None else mavlink.MAVLink(None)
            out += [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
            self.sock.settimeout(0.05)

    def close(self):
        self.sock.close()


def make_link(key=None, runs_mission=True):
    params = ParamServer(values={"SYS_FAILURE_EN": 1.0})
    missions = MissionProtocol()
    lines = []
    gcs_sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the configured GCS address (telemetry)
    gcs_sink.bind(("127.0.0.1", 0))
    link = GcsLink(0, 1, params, missions, CommandHandler(params, missions, runs_mission=runs_mission),
                   bind=("127.0.0.1", 0), gcs=gcs_sink.getsockname(), home=HOME, log=lines.append, signing_key=key)
    return link, lines, gcs_sink


@pytest.fixture
def signed():
    link, lines, sink = make_link(KEY)
    gcs, intruder = Peer(link.address, KEY), Peer(link.address)
    try:
        yield link, gcs, intruder, lines
    finally:
        for x in (link, gcs, intruder, sink):
            x.close()


@pytest.fixture
def unsigned():
    link, lines, sink = make_link(None)
    gcs = Peer(link.address)
    try:
        yield link, gcs, lines
    finally:
        for x in (link, gcs, sink):
            x.close()


def inject(motor=2, loss=0.15, at=28.0):
    return mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0, 101, 5, motor, loss, at, 0, 0)


def texts_of(msgs) -> list[str]:
    """The STATUSTEXTs in ``msgs`` as whole texts (chunks joined by their id, as QGC joins them)."""
    whole: dict = {}
    for k, m in enumerate(of(msgs, "STATUSTEXT")):
        whole.setdefault(m.id or f"single{k}", []).append(m.text)
    return ["".join(parts) for parts in whole.values()]


def of(msgs, kind):
    return [m for m in msgs if m.get_type() == kind]


def test_signed_inject_failure_acts_and_unsigned_is_denied(signed):
    link, gcs, intruder, lines = signed
    gcs.send(inject())
    actions = link.poll(1_000_000)
    replies = gcs.receive()
    ack = of(replies, "COMMAND_ACK")[0]
    assert ack.get_signed() and (ack.command, ack.result) == (mavlink.MAV_CMD_INJECT_FAILURE, ACCEPTED)
    assert actions == [InjectFailure(2, pytest.approx(0.15, abs=1e-7), 28.0)]
    # the same command unsigned: DENIED with the reason, no action
    intruder.send(inject())
    assert link.poll(1_010_000) == []
    replies = intruder.receive()
    assert [(a.command, a.result) for a in of(replies, "COMMAND_ACK")] == [(mavlink.MAV_CMD_INJECT_FAILURE, DENIED)]
    assert "unsigned" in of(replies, "STATUSTEXT")[0].text
    # unsigned PARAM_SET: PARAM_ERROR PERMISSION_DENIED, nothing written
    intruder.send(mavlink.MAVLink_param_set_message(1, 1, b"SYS_FAILURE_EN", 0.0, mavlink.MAV_PARAM_TYPE_REAL32))
    link.poll(1_020_000)
    replies = intruder.receive()
    assert [e.error for e in of(replies, "PARAM_ERROR")] == [mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED]
    assert of(replies, "PARAM_VALUE") == [] and link.params.get("SYS_FAILURE_EN") == 1.0
    # unsigned mission clear and disarm: refused; unsigned reads: dropped, not answered
    intruder.send(mavlink.MAVLink_mission_clear_all_message(1, 1, 0))
    intruder.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                                      0, 0, 0, 0, 0))
    intruder.send(mavlink.MAVLink_param_request_list_message(1, 1))
    intruder.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    assert link.poll(1_030_000) == []
    replies = intruder.receive()
    assert [a.type for a in of(replies, "MISSION_ACK")] == [mavlink.MAV_MISSION_DENIED]
    assert [a.result for a in of(replies, "COMMAND_ACK")] == [DENIED]
    assert of(replies, "PARAM_VALUE") == [] and link.params.lists_in_flight == 0
    # 6 unsigned frames refused; as bad input: the 2 dropped reads and the 4 refusals' reasons (rate-limited)
    assert link.counters["refused_unsigned"] == 6 and link.bad_input["unsigned"] == 6
    assert intruder.addr not in link._destinations()  # an unsigned sender gets no telemetry
    assert gcs.addr in link._destinations()


def test_wrong_key_and_replayed_frames_are_dropped(signed):
    link, gcs, _, lines = signed
    stranger = Peer(link.address, OTHER_KEY, link_id=7)
    try:
        stranger.send(inject())
        assert link.poll(1_000_000) == [] and stranger.receive(0.2) == []  # not answered at all
        assert link.signing.rejected["bad signature"] == 1 and link.bad_input["signature"] == 1
        frame = gcs.send(inject(motor=3))
        assert len(link.poll(1_010_000)) == 1
        gcs.sock.sendto(frame, link.address)  # a recorded signed frame, sent again
        assert link.poll(1_020_000) == []
        assert link.signing.rejected["replayed timestamp"] == 1
        # a forged frame with a huge timestamp does not lock the genuine stream out (pymavlink would)
        forged = bytearray(frame)
        forged[-12:-6] = (2 ** 48 - 1).to_bytes(6, "little")
        gcs.sock.sendto(bytes(forged), link.address)
        assert link.poll(1_030_000) == [] and link.signing.rejected["bad signature"] == 2
        gcs.receive(0.2)
        gcs.send(inject(motor=4))
        assert [a.motor for a in link.poll(1_040_000)] == [4]
    finally:
        stranger.close()


def test_a_bad_command_costs_no_other_message_of_the_poll(unsigned):
    """DO_SET_MODE with NaN raised inside the handler (issue 12): no ACK, and the INJECT_FAILURE
    of the same poll, already ACKed, was lost. Now: DENIED naming the field, the failure acts."""
    link, gcs, _ = unsigned
    gcs.send(inject(at=0.0))
    gcs.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, math.nan, 4, 3, 0, 0, 0, 0))
    gcs.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_INJECT_FAILURE, 0, 101, 5, 1, 0.5, 1e30,
                                                  0, 0))
    time.sleep(0.05)
    actions = link.poll(2_000_000)
    replies = gcs.receive()
    acks = [(a.command, a.result) for a in of(replies, "COMMAND_ACK")]
    assert acks == [(mavlink.MAV_CMD_INJECT_FAILURE, ACCEPTED), (mavlink.MAV_CMD_DO_SET_MODE, DENIED),
                    (mavlink.MAV_CMD_INJECT_FAILURE, DENIED)]
    texts = [t.text for t in of(replies, "STATUSTEXT")]
    assert "param1" in texts[0] and "nan" in texts[0]  # the field and the value
    assert "param5" in texts[1]  # activation time 1e30 s: beyond now + MAX_SCHEDULE_S
    assert actions == [InjectFailure(2, pytest.approx(0.15, abs=1e-7), 2.0)]


def _upload_step(link, peer, t):
    link.poll(t)
    return peer.receive(0.2)


def test_two_ground_stations_with_the_same_ids_cancel_the_upload(unsigned):
    """Both 255/190 upload at once: neither gets ACCEPTED, the stored mission is not a mix."""
    link, a, _ = unsigned
    b = Peer(link.address)
    try:
        old = items_from_local([("waypoint", (10.0, 0.0, -50.0), 5.0, 0.5)], HOME)
        link.missions.items = tuple(old)
        mission_a = items_from_local([("waypoint", (20.0, 0.0, -30.0), 1.0, 0.5), ("payload", 150.0)], HOME)
        mission_b = items_from_local([("speed", 1.0), ("waypoint", (0.0, 20.0, -30.0), 1.0, 0.5)], HOME)
        a.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0))
        req = of(_upload_step(link, a, 0), "MISSION_REQUEST_INT")
        assert [r.seq for r in req] == [0]
        a.send(item_to_msg(mission_a[0], 1, 1, False))
        assert [r.seq for r in of(_upload_step(link, a, 10_000), "MISSION_REQUEST_INT")] == [1]
        b.send(mavlink.MAVLink_mission_count_message(1, 1, 2, 0))  # the second station, same ids
        link.poll(20_000)
        to_b, to_a = b.receive(0.2), a.receive(0.2)
        assert [m.type for m in of(to_b, "MISSION_ACK")] == [mavlink.MAV_MISSION_DENIED]
        assert [m.type for m in of(to_a, "MISSION_ACK")] == [mavlink.MAV_MISSION_OPERATION_CANCELLED]
        a.send(item_to_msg(mission_a[1], 1, 1, False))
        b.send(item_to_msg(mission_b[0], 1, 1, False))
        link.poll(30_000)
        assert of(a.receive(0.2) + b.receive(0.2), "MISSION_REQUEST_INT") == []
        assert link.missions.items == tuple(old) and link.missions.state == "idle"
    finally:
        b.close()


def test_a_flood_is_handled_within_the_poll_budget(unsigned):
    """10,000 datagrams queued: one poll handles at most POLL_MAX_DATAGRAMS of them."""
    link, gcs, lines = unsigned
    link._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    hb = gcs.frame(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    for k in range(10_000):
        gcs.sock.sendto(hb if k % 2 else b"\x00garbage", link.address)
    time.sleep(0.1)
    before = link.counters["received"] + link.counters["dropped"]
    t0 = time.perf_counter()
    link.poll(0)
    wall = time.perf_counter() - t0
    handled = link.counters["received"] + link.counters["dropped"] - before
    assert 0 < handled <= POLL_MAX_DATAGRAMS and link.counters["deferred_polls"] == 1
    assert wall < 0.25  # s: 64 small datagrams (a few ms; margin for a loaded machine); the unbounded loop took seconds (3.4x -> 0.007x lockstep)
    polls = 1
    while link.poll(10_000 * polls) == [] and link.counters["deferred_polls"] == polls:
        polls += 1
    # bad input is counted, not logged a line a datagram: LOG_FIRST lines a 10 s window, then a count
    assert link.bad_input["bad data"] >= 64 * polls // 2 - 1
    assert sum("dropped" in ln for ln in lines) == LOG_FIRST  # ~5,000 bad datagrams, 5 lines
    for _ in range(100):
        gcs.sock.sendto(b"\x00garbage", link.address)
    time.sleep(0.05)
    link.poll(10_000 * polls + 20_000_000)  # 20 s later: one summary line with the count
    summary = [ln for ln in lines if "more bad inputs in the last" in ln]
    assert len(summary) == 1 and "bad data" in summary[0]
    n = int(summary[0].split("dropped ")[1].split()[0])
    assert n == link.bad_input["bad data"] - LOG_FIRST  # every bad datagram counted, 5 of them logged


def test_one_datagram_of_list_requests_makes_one_paced_list(unsigned):
    """A 64 KB datagram of PARAM_REQUEST_LIST frames answered 425,789 PARAM_VALUE (issue 12): now
    DATAGRAM_MAX_BYTES of it are parsed, POLL_MAX_FRAMES handled, and the sender gets one list."""
    link, gcs, _ = unsigned
    frame = gcs.frame(mavlink.MAVLink_param_request_list_message(1, 1))
    gcs.sock.sendto(frame * (65_000 // len(frame)), link.address)
    time.sleep(0.05)
    link.poll(0)
    assert link.bad_input["oversize"] == 1 and link.params.lists_in_flight == 1
    assert link.counters["received"] == min(POLL_MAX_FRAMES, DATAGRAM_MAX_BYTES // len(frame))
    k = 1
    while link.params.lists_in_flight:
        link.poll(10_000 * k)
        k += 1
    values = []
    while batch := of(gcs.receive(0.2), "PARAM_VALUE"):
        values += batch
    assert len(values) == len(link.params.names)


def test_hold_and_set_current_refused_where_the_mission_does_not_run():
    link, lines, sink = make_link(None, runs_mission=False)
    link.missions.runs_mission = False
    gcs = Peer(link.address)
    try:
        link.missions.items = tuple(items_from_local([("waypoint", (10.0, 0.0, -50.0), 5.0, 0.5)], HOME))
        gcs.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0))
        gcs.send(mavlink.MAVLink_mission_set_current_message(1, 1, 0))
        assert link.poll(0) == []
        replies = gcs.receive()
        assert [a.result for a in of(replies, "COMMAND_ACK")] == [DENIED]
        # two refusal texts; a text over 50 characters comes as MAVLink 2 chunks (one id, chunk_seq 0, 1, ...)
        assert of(replies, "MISSION_CURRENT") == [] and len(texts_of(replies)) == 2
    finally:
        for x in (link, gcs, sink):
            x.close()


class VehicleLoop:
    """Runs a GcsLink as the autopilot does (poll + telemetry every 10 ms) in a thread."""

    def __init__(self, link):
        import threading
        self.link, self.actions, self.stop = link, [], threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self):
        import numpy as np
        k = 0
        st = VehicleStatus(False, "HOLD", np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
        while not self.stop.is_set():
            self.actions += self.link.poll(k * 10_000)
            self.link.send_telemetry(k * 10_000, st)
            k += 1
            time.sleep(0.01)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(2.0)


def test_ground_station_client_with_and_without_the_key():
    """The client's --signing-key path against a signing vehicle, over real sockets: with the
    key, commands act and a read-only parameter is refused by PARAM_ERROR; without it, the
    vehicle is still seen (signed frames read fine) but a command is DENIED."""
    from ground_station.client.mavlink_client import CommandFailed, GroundStation, ParamRefused
    with GroundStation(port=0, signing_key=KEY) as gs, GroundStation(port=0) as plain:
        link, lines, sink = make_link(KEY)
        link.gcs = ("127.0.0.1", gs.port)
        link._peers.append(("127.0.0.1", plain.port))  # as if the keyless station had been heard
        try:
            with VehicleLoop(link) as loop:
                gs.wait_heartbeat(1, 5.0)
                plain.wait_heartbeat(1, 5.0)
                assert gs.inject_failure(1, 3, 0.25) == ACCEPTED
                with pytest.raises(ParamRefused, match="READ_ONLY"):
                    gs.param_set(1, "FORM_GAMMA_Y", 12.0)
                assert gs.param_set(1, "SYS_FAILURE_EN", 1.0) == 1.0
                with pytest.raises(CommandFailed, match="DENIED") as e:
                    plain.inject_failure(1, 4, 0.5, retries=0)
                assert e.value.result == DENIED
            assert [a.motor for a in loop.actions if isinstance(a, InjectFailure)] == [3]
            assert gs.refused["unsigned"] == 0 and gs.refused["signature"] == 0
        finally:
            link.close()
            sink.close()


def test_a_keyed_client_names_an_unsigned_vehicle():
    from ground_station.client.mavlink_client import GcsTimeout, GroundStation
    with GroundStation(port=0, signing_key=KEY) as gs:
        link, lines, sink = make_link(None)
        link.gcs = ("127.0.0.1", gs.port)
        try:
            with VehicleLoop(link):
                with pytest.raises(GcsTimeout, match="unsigned"):
                    gs.wait_heartbeat(1, 1.5)
        finally:
            link.close()
            sink.close()
