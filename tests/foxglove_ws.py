"""A minimal client of the Foxglove WebSocket protocol v1 for the live-view tests (the one the
Foxglove app speaks: RFC 6455 frames, subprotocol foxglove.websocket.v1 or foxglove.sdk.v1 (the
SDK picks the latter), JSON ops, binary messageData = op 0x01, u32 subscription id, u64 log
time [ns], payload)."""
import base64
import json
import os
import socket
import struct


class WsClient:
    def __init__(self, port: int):
        self.s = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        key = base64.b64encode(os.urandom(16)).decode()
        self.s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                        f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                        "Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.s.recv(1)
        assert head.startswith(b"HTTP/1.1 101"), head
        assert b"sec-websocket-protocol: foxglove.sdk.v1" in head.lower()  # the SDK picks its own of the two

    def _read(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = self.s.recv(n - len(out))
            assert chunk, "server closed"
            out += chunk
        return out

    def recv(self):
        """(opcode, payload) of the next frame (the server's frames are unmasked)."""
        b0, b1 = self._read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", self._read(8))[0]
        return b0 & 0x0F, self._read(n)

    def send_json(self, doc) -> None:
        data = json.dumps(doc).encode()
        mask = os.urandom(4)
        head = bytes((0x81, 0x80 | 126)) + struct.pack(">H", len(data)) if len(data) > 125 else \
            bytes((0x81, 0x80 | len(data)))
        self.s.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def advertised(self, topics: set, timeout_s: float = 5.0) -> dict:
        """topic -> channel of the server's advertise ops, until every topic of ``topics`` came."""
        import time
        channels: dict = {}
        deadline = time.monotonic() + timeout_s
        while not topics <= set(channels) and time.monotonic() < deadline:
            op, data = self.recv()
            if op == 1:
                doc = json.loads(data)
                if doc["op"] == "advertise":
                    channels.update({c["topic"]: c for c in doc["channels"]})
        return channels

    def message(self):
        """(subscription id, log time [ns], payload) of the next messageData frame; None: closed."""
        while True:
            try:
                op, data = self.recv()
            except (AssertionError, OSError):
                return None
            if op == 8:  # close
                return None
            if op == 2 and data[0] == 0x01:
                sub, t_ns = struct.unpack_from("<IQ", data, 1)
                return sub, t_ns, data[13:]
