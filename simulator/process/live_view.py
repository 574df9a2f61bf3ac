"""The simulator's live view: a Foxglove WebSocket server (foxglove-sdk) on 127.0.0.1 that shows
the plant's truth as the run goes, in the channels of ``contract/foxglove_scene.py``: ``/scene``
(both vehicles, the payload, the cables) and ``/formation`` (the numbers below) every
PUBLISH_EVERY-th truth row (20 Hz of simulated time), ``/tf`` every TF_EVERY-th row so that a
viewer that connects late gets the frames. Open Foxglove, "Open connection", ws://127.0.0.1:PORT.

Only loopback: the server never binds another address. Publishing costs the lockstep loop one
message build per 50 ms simulated; with no viewer connected foxglove-sdk drops the messages.
"""
from __future__ import annotations

from contract.foxglove_scene import SceneChannels

PUBLISH_EVERY = 5  # truth rows (100 Hz) per scene: 20 Hz
TF_EVERY = 100  # truth rows per /tf: 1 Hz
HOST = "127.0.0.1"
# /formation: field -> (truth_log group, count)
FIELDS = {"t": 1, "r1": 3, "r2": 3, "r_l": 3, "v_l": 3, "swing": 1, "swing_rate": 1, "payload_mass": 1,
          "cable_tension_1": 1, "cable_tension_2": 1}


class LiveView:
    def __init__(self, port: int, slices: dict):
        import foxglove
        self.ctx = foxglove.Context()
        self.server = foxglove.start_server(name="slung simulator (truth)", host=HOST, port=int(port), context=self.ctx)
        self.port = self.server.port
        self.ch = SceneChannels(self.ctx, FIELDS)
        self._s = slices
        self.rows = 0

    def row(self, row) -> None:
        """One truth row ((N_COLUMNS,) float64, ``truth_log.SLICES`` names its columns)."""
        n = self.rows
        self.rows += 1
        if n % PUBLISH_EVERY:
            return
        s = self._s
        t_ns = int(round(row[0] * 1e9))
        if n % TF_EVERY == 0:
            self.ch.log_frames(t_ns)
        self.ch.log_scene(t_ns, row[s["r1"]], row[s["q1"]], row[s["r2"]], row[s["q2"]], row[s["r_l"]])
        self.ch.log_formation(t_ns, {k: (float(row[s[k]][0]) if c == 1 else row[s[k]].tolist())
                                     for k, c in FIELDS.items()})

    def close(self) -> None:
        self.server.stop()
