"""The simulator's live view (simulator/process/live_view.py): a real Foxglove WebSocket server
on 127.0.0.1, spoken to by a minimal client of the Foxglove WebSocket protocol v1 (the one the
Foxglove app speaks: RFC 6455 frames, subprotocol foxglove.websocket.v1 or foxglove.sdk.v1 (this
SDK picks the latter), JSON ops, binary messageData = op 0x01, u32 subscription id, u64 log
time [ns], payload)."""
import json
import struct
import time

import pytest

from tests.foxglove_ws import WsClient

pytestmark = pytest.mark.unit


def test_a_websocket_client_receives_the_channels_and_the_truth():
    """The server advertises /scene (foxglove.SceneUpdate, protobuf), /tf and /formation (JSON);
    subscribed to /formation, the client receives agent 1's true position as the truth log
    recorded it (the same float64 value, through JSON)."""
    from simulator.plant.trim import hover_trim
    from simulator.plant.truth import TRUTH
    from simulator.plant.world import World
    from simulator.process.live_view import LiveView
    from simulator.process.truth_log import SLICES, TruthLog
    view = LiveView(0, SLICES)  # port 0: any free port
    try:
        assert view.port > 0
        client = WsClient(view.port)
        channels = {}
        deadline = time.monotonic() + 5.0
        while len(channels) < 3 and time.monotonic() < deadline:
            op, data = client.recv()
            if op == 1:
                doc = json.loads(data)
                if doc["op"] == "advertise":
                    channels.update({c["topic"]: c for c in doc["channels"]})
        assert set(channels) == {"/scene", "/tf", "/formation"}
        assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate" and channels["/formation"]["encoding"] == "json"
        client.send_json({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels["/formation"]["id"]}]})
        time.sleep(0.3)  # the subscription reaches the server before the rows are published
        trim = hover_trim(TRUTH)
        world = World(TRUTH, trim.state, trim.rotor_cmd, seed=1)
        log = TruthLog(TRUTH, None, live=view)
        for r in range(10):  # rows 0 and 5 are published (20 Hz)
            log.record(5 * r, 5 * r * world.dt, world.plant, trim.rotor_cmd)
            for _ in range(5):
                world.step(trim.rotor_cmd)
        while True:
            op, data = client.recv()
            if op == 2 and data[0] == 0x01:
                break
        sub, t_ns = struct.unpack_from("<IQ", data, 1)
        msg = json.loads(data[13:])
        assert sub == 7 and t_ns == 0 and msg["t"] == 0.0
        assert msg["r1"] == pytest.approx(list(trim.state[0:3]), abs=1e-12)  # agent 1 at its trim position
        assert msg["payload_mass"] == float(world.plant.payload_mass)  # the scenario's 100 kg, unchanged
    finally:
        view.close()
