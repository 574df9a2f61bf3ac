"""Ports, hosts and process names of the SITL (PX4 SITL conventions), and the offset
arithmetic that lets several runs share one machine (``slung sitl --port-offset N``).

Vehicle i = 0, 1 is MAVLink system i + 1. Its autopilot connects to the simulator on TCP
HIL_PORT_BASE + i and talks to ground stations on UDP from VEHICLE_PORT_BASE + i to GCS_PORT, and
to an API client (MAVSDK, MAVROS: PX4 SITL's offboard link) from API_LOCAL_PORT_BASE + i to
API_PORT_BASE + i (PX4's ROMFS init.d-posix/px4-rc.mavlink).
The Zenoh peers (two autopilots, two formation nodes, the launcher) listen on TCP
ZENOH_PORT_BASE + role, role = 0 .. N_ZENOH_PEERS - 1 (``autopilot/links/zenoh_link.py``). An offset
N moves every MAVLink port by N and the Zenoh block by ZENOH_OFFSET_STRIDE x N.
"""
from __future__ import annotations

from dataclasses import dataclass

HOST = "127.0.0.1"  # loopback by default (ARCHITECTURE.md, Trust)
HIL_PORT_BASE = 4560  # TCP, the simulator listens on 4560 + i for vehicle i (PX4 SITL)
GCS_PORT = 14550  # UDP, ground stations (QGroundControl / MAVProxy default, PX4 SITL)
VEHICLE_PORT_BASE = 18570  # UDP, autopilot i sends from 18570 + i (PX4 SITL)
API_PORT_BASE = 14540  # UDP, autopilot i's API link sends to 14540 + i (MAVSDK's udpin://:14540; PX4 SITL)
API_LOCAL_PORT_BASE = 14580  # UDP, autopilot i's API link sends from 14580 + i (PX4 SITL)
ZENOH_PORT_BASE = 7450  # TCP, Zenoh peer of role j listens on 7450 + j
N_ZENOH_PEERS = 5  # Zenoh roles: autopilot 1, 2, formation node 1, 2, ground station
ZENOH_OFFSET_STRIDE = 10  # Zenoh ports per port offset (>= N_ZENOH_PEERS)
N_VEHICLES = 2
# the SITL's child processes, as ``slung sitl`` names them (logs/<name>.log, pids.json)
PROCESS_NAMES = ("simulator", "autopilot1", "autopilot2", "formation1", "formation2")

assert ZENOH_OFFSET_STRIDE >= N_ZENOH_PEERS
# the largest offset whose every port is a valid one (the Zenoh block is the highest: 7450 + 10 N + 4)
MAX_OFFSET = (65535 - ZENOH_PORT_BASE - (N_ZENOH_PEERS - 1)) // ZENOH_OFFSET_STRIDE  # 5808


def offset_problem(offset: int) -> str | None:
    """Why ``--port-offset offset`` cannot be used (None: it can)."""
    if not 0 <= offset <= MAX_OFFSET:
        return (f"--port-offset {offset}: allowed 0 .. {MAX_OFFSET} (the Zenoh ports "
                f"{ZENOH_PORT_BASE} + {ZENOH_OFFSET_STRIDE} x offset must stay below 65536)")
    return None


def sysid(i: int) -> int:
    """MAVLink system id of vehicle i (0-based): i + 1."""
    return i + 1


@dataclass
class Ports:
    """The ports of one run, moved by ``offset`` (0: the defaults above)."""
    offset: int = 0

    def __post_init__(self):
        why = offset_problem(self.offset)
        if why:
            raise ValueError(why)

    def sim(self, i: int) -> int:
        """TCP port the simulator listens on for vehicle i."""
        return HIL_PORT_BASE + i + self.offset

    def local(self, i: int) -> int:
        """UDP port autopilot i sends from."""
        return VEHICLE_PORT_BASE + i + self.offset

    def api(self, i: int) -> int:
        """UDP port autopilot i's API link sends to (an SDK listens there)."""
        return API_PORT_BASE + i + self.offset

    def api_local(self, i: int) -> int:
        """UDP port autopilot i's API link sends from."""
        return API_LOCAL_PORT_BASE + i + self.offset

    @property
    def gcs(self) -> int:
        """UDP port of the ground station."""
        return GCS_PORT + self.offset

    @property
    def zenoh(self) -> int:
        """TCP port of Zenoh role 0 (role j: zenoh + j)."""
        return ZENOH_PORT_BASE + ZENOH_OFFSET_STRIDE * self.offset
