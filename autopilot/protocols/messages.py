"""Messages that cross process boundaries over Zenoh, declared once (version 2: the Reference
carries the mission's payload mass, the Estimate the hover-thrust estimate).

Every message is a fixed little-endian binary layout: a common header then float64 fields.
Time is the simulator's ``time_usec`` of the step the data belongs to (lockstep: each
control step uses data stamped with that step). Frames: NED [m, m/s, m/s^2], FRD body,
quaternion [w, x, y, z] body -> NED, forces [N].

Key expressions are built by :func:`key` only: ``slung/v1/<namespace>/<topic>[/<agent>]``;
the namespace separates simultaneous runs on one machine.

| topic          | publisher            | subscribers                  | content                         |
|----------------|----------------------|------------------------------|---------------------------------|
| estimate/<i>   | autopilot i          | formation nodes 1 and 2      | :class:`Estimate`               |
| reference      | autopilot 1 (mission)| formation nodes, autopilot 2 | :class:`Reference`              |
| setpoint/<i>   | formation node i     | autopilot i                  | :class:`Setpoint`               |
| l1_share/2     | formation node 1     | formation node 2             | :class:`L1Share`                |
| param_update/<i> | autopilot i        | formation nodes, the other autopilot | :class:`ParamUpdate`    |
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

VERSION = 2
PREFIX = "slung"

# header: version u8, message type u8, agent u8, flags u8, seq u32, time_usec u64
_HEADER = struct.Struct("<BBBBIQ")

TYPE_ESTIMATE, TYPE_REFERENCE, TYPE_SETPOINT, TYPE_L1_SHARE = 1, 2, 3, 4
TYPE_PARAM_UPDATE = 5
TOPICS = ("estimate", "reference", "setpoint", "l1_share", "param_update")

# Setpoint.mode: what the formation node could compute (fallback chain, issue 6)
MODE_L1, MODE_BASELINE, MODE_HOVER = 0, 1, 2


class MessageError(ValueError):
    """A payload that does not decode: names the message and what was wrong."""


def key(namespace: str, topic: str, agent: int | None = None) -> str:
    """The key expression of a topic: ``slung/v1/<namespace>/<topic>[/<agent>]`` (agent 1 or 2)."""
    if not namespace or "/" in namespace or "*" in namespace:
        raise ValueError(f"zenoh namespace {namespace!r}: a non-empty name without '/' or '*'")
    if topic not in TOPICS:
        raise ValueError(f"zenoh topic {topic!r}: allowed {', '.join(TOPICS)}")
    k = f"{PREFIX}/v{VERSION}/{namespace}/{topic}"
    if agent is not None:
        if agent not in (1, 2):
            raise ValueError(f"agent {agent}: allowed 1 or 2")
        k += f"/{agent}"
    return k


def _pack(mtype: int, agent: int, flags: int, seq: int, time_usec: int, values) -> bytes:
    v = np.asarray(values, dtype="<f8")
    return _HEADER.pack(VERSION, mtype, agent, flags, seq & 0xFFFFFFFF, time_usec) + v.tobytes()


# the agent byte each message may carry (the table above: a Reference comes from Agent 1, the
# L1 share goes to Agent 2)
_AGENTS = {TYPE_ESTIMATE: (1, 2), TYPE_SETPOINT: (1, 2), TYPE_REFERENCE: (1,), TYPE_L1_SHARE: (2,),
           TYPE_PARAM_UPDATE: (1, 2)}


def _unpack(buf: bytes, mtype: int, n: int, name: str):
    if len(buf) != _HEADER.size + 8 * n:
        raise MessageError(f"{name}: {len(buf)} bytes, expected {_HEADER.size + 8 * n}")
    ver, t, agent, flags, seq, time_usec = _HEADER.unpack_from(buf)
    if ver != VERSION or t != mtype:
        raise MessageError(f"{name}: version {ver} type {t}, expected version {VERSION} type {mtype}")
    if agent not in _AGENTS[mtype]:
        raise MessageError(f"{name}: agent {agent}, allowed {' or '.join(map(str, _AGENTS[mtype]))}")
    vals = np.frombuffer(buf, dtype="<f8", count=n, offset=_HEADER.size)
    if not np.all(np.isfinite(vals)):
        raise MessageError(f"{name}: non-finite field")
    return agent, flags, seq, time_usec, vals


# Estimate.values: the float64 fields in wire order, one (17,) array; the formation core reads it
# as it is (``autopilot/formation/core.py``), so the estimate has one form from the EKF to the kernel
E_POS, E_VEL, E_QUAT, E_ACCEL, E_THRUST, E_HOVER, E_RATIO, E_INNOV = 0, 3, 6, 10, 13, 14, 15, 16
E_SIZE = 17


class Estimate:
    """A vehicle's state estimate at time_usec (EKF outputs, plus what swing estimation needs).

    Fields (views of ``values`` (E_SIZE,) float64, the wire order, E_* offsets):
      position (3,) m, NED about the shared origin;
      velocity (3,) m/s, NED;
      quat (4,) [w, x, y, z] body -> NED;
      accel_body (3,) m/s^2, bias-corrected specific force, body FRD, mean over the period;
      thrust N, collective thrust the vehicle commanded (nominal rotor model);
      hover_thrust N, the autopilot's hover-thrust estimate (hover_thrust.py; for logs);
      hte_test_ratio -, its last innovation test ratio (for logs);
      hte_innov m/s^2, its last vertical-acceleration innovation (for logs).
    agent: 1 or 2; time_usec: us, simulator time of the HIL_SENSOR sample; seq: message counter.
    """

    __slots__ = ("agent", "time_usec", "values", "seq")
    N = E_SIZE

    def __init__(self, agent: int, time_usec: int, position, velocity, quat, accel_body, thrust: float,
                 seq: int = 0, hover_thrust: float = 0.0, hte_test_ratio: float = 0.0, hte_innov: float = 0.0):
        v = np.empty(E_SIZE)
        v[E_POS:E_POS + 3] = position
        v[E_VEL:E_VEL + 3] = velocity
        v[E_QUAT:E_QUAT + 4] = quat
        v[E_ACCEL:E_ACCEL + 3] = accel_body
        v[E_THRUST], v[E_HOVER], v[E_RATIO], v[E_INNOV] = thrust, hover_thrust, hte_test_ratio, hte_innov
        self.agent, self.time_usec, self.values, self.seq = agent, time_usec, v, seq

    @classmethod
    def from_values(cls, agent: int, time_usec: int, values: np.ndarray, seq: int = 0) -> "Estimate":
        """The Estimate whose fields are ``values`` (E_SIZE,) float64 (taken, not copied)."""
        e = cls.__new__(cls)
        e.agent, e.time_usec, e.values, e.seq = agent, time_usec, values, seq
        return e

    position = property(lambda self: self.values[E_POS:E_POS + 3])
    velocity = property(lambda self: self.values[E_VEL:E_VEL + 3])
    quat = property(lambda self: self.values[E_QUAT:E_QUAT + 4])
    accel_body = property(lambda self: self.values[E_ACCEL:E_ACCEL + 3])
    thrust = property(lambda self: float(self.values[E_THRUST]))
    hover_thrust = property(lambda self: float(self.values[E_HOVER]))
    hte_test_ratio = property(lambda self: float(self.values[E_RATIO]))
    hte_innov = property(lambda self: float(self.values[E_INNOV]))

    def __repr__(self) -> str:
        return f"Estimate(agent={self.agent}, time_usec={self.time_usec}, seq={self.seq}, values={self.values!r})"

    def encode(self) -> bytes:
        return _pack(TYPE_ESTIMATE, self.agent, 0, self.seq, self.time_usec, self.values)

    @classmethod
    def decode(cls, buf: bytes) -> "Estimate":
        agent, _, seq, t, v = _unpack(buf, TYPE_ESTIMATE, cls.N, "Estimate")
        return cls.from_values(agent, t, v.astype(np.float64), seq)  # a native, writable copy


@dataclass
class Reference:
    """The formation's reference point at time_usec (from Agent 1's mission)."""

    time_usec: int
    position: np.ndarray  # (3,) m, r_r NED
    velocity: np.ndarray  # (3,) m/s, v_r NED
    jump: np.ndarray  # (3,) m, step of r_r at this sample (waypoint switch), else zeros
    mission_index: int = -1  # current waypoint (0-based), -1 for a trajectory
    finished: bool = False
    seq: int = 0
    payload_mass_kg: float = 0.0  # kg, the payload mass of the mission's last USER_1 item that fired
    # (0: none yet; the formation's trim follows it with FORM_MASS_FF = 1)
    # the mission's progress as vehicle 1 reports it, so that vehicle 2 reports the same
    # (MISSION_CURRENT, MISSION_ITEM_REACHED): the stored mission's current item (-1: none), the
    # last item reached (-1: none yet) and how many were reached since the mission started
    current_item: int = -1
    reached_item: int = -1
    reached_count: int = 0
    N = 14

    def encode(self) -> bytes:
        return _pack(TYPE_REFERENCE, 1, int(self.finished), self.seq, self.time_usec,
                     np.concatenate([self.position, self.velocity, self.jump,
                                     [self.mission_index, self.payload_mass_kg, self.current_item, self.reached_item,
                                      self.reached_count]]))

    @classmethod
    def decode(cls, buf: bytes) -> "Reference":
        _, flags, seq, t, v = _unpack(buf, TYPE_REFERENCE, cls.N, "Reference")
        return cls(t, v[0:3].copy(), v[3:6].copy(), v[6:9].copy(), int(v[9]), bool(flags & 1), seq, float(v[10]),
                   int(v[11]), int(v[12]), int(v[13]))


@dataclass
class Setpoint:
    """Acceleration setpoint for one autopilot at time_usec (PX4 kinematic: thrust = m (a - g e_z))."""

    agent: int
    time_usec: int
    accel: np.ndarray  # (3,) m/s^2, NED, includes the L1 share
    yaw: float = 0.0  # rad
    l1_accel: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) m/s^2, the L1 part (for logs)
    swing: np.ndarray = field(default_factory=lambda: np.zeros(2))  # (2,) rad, rad/s: the node's swing estimate
    mode: int = MODE_L1
    seq: int = 0
    N = 9

    def encode(self) -> bytes:
        return _pack(TYPE_SETPOINT, self.agent, self.mode, self.seq, self.time_usec,
                     np.concatenate([self.accel, [self.yaw], self.l1_accel, self.swing]))

    @classmethod
    def decode(cls, buf: bytes) -> "Setpoint":
        agent, mode, seq, t, v = _unpack(buf, TYPE_SETPOINT, cls.N, "Setpoint")
        return cls(agent, t, v[0:3].copy(), float(v[3]), v[4:7].copy(), v[7:9].copy(), mode, seq)


@dataclass
class L1Share:
    """Agent 2's share of the L1 layer, computed on Agent 1 (Section 3.3): a force [N, NED]."""

    time_usec: int
    force: np.ndarray  # (3,) N
    seq: int = 0
    N = 3

    def encode(self) -> bytes:
        return _pack(TYPE_L1_SHARE, 2, 0, self.seq, self.time_usec, self.force)

    @classmethod
    def decode(cls, buf: bytes) -> "L1Share":
        _, _, seq, t, v = _unpack(buf, TYPE_L1_SHARE, cls.N, "L1Share")
        return cls(t, v[0:3].copy(), seq)


PARAM_SLOTS = 32  # ParamUpdate.values: slot j is autopilot.nominal.LIVE_FORMATION[j] (at most 32 names)


@dataclass
class ParamUpdate:
    """Formation and L1 parameters a vehicle accepted in flight (PARAM_SET to autopilot ``agent``),
    to be applied by both formation nodes from the formation step stamped ``time_usec`` on (the
    first formation step whose Estimates the autopilot had not published yet, so both nodes
    switch at the same step; ``autopilot/formation/live_params.py``).

    mask: bit j set = slot j carries a new value; values (PARAM_SLOTS,): slot j is the value of
    ``autopilot.nominal.LIVE_FORMATION[j]`` in its unit (unset slots 0). Several PARAM_SETs for
    the same stamp travel in one message (the later sample of a stamp holds every bit)."""

    agent: int
    time_usec: int
    mask: int
    values: np.ndarray = field(default_factory=lambda: np.zeros(PARAM_SLOTS))
    seq: int = 0
    N = 1 + PARAM_SLOTS

    def encode(self) -> bytes:
        if not 0 <= self.mask < 1 << PARAM_SLOTS:
            raise MessageError(f"ParamUpdate: mask {self.mask} outside [0, 2^{PARAM_SLOTS})")
        return _pack(TYPE_PARAM_UPDATE, self.agent, 0, self.seq, self.time_usec,
                     np.concatenate([[float(self.mask)], np.asarray(self.values, float)]))

    @classmethod
    def decode(cls, buf: bytes) -> "ParamUpdate":
        agent, _, seq, t, v = _unpack(buf, TYPE_PARAM_UPDATE, cls.N, "ParamUpdate")
        mask = v[0]
        if not (mask == int(mask) and 0 <= mask < 1 << PARAM_SLOTS):
            raise MessageError(f"ParamUpdate: mask {mask!r} is not a whole number in [0, 2^{PARAM_SLOTS})")
        return cls(agent, t, int(mask), v[1:].copy(), seq)

    def items(self, names) -> list[tuple[str, float]]:
        """[(name, value)] of the slots set, ``names`` the slot order (nominal.LIVE_FORMATION)."""
        return [(names[j], float(self.values[j])) for j in range(min(len(names), PARAM_SLOTS))
                if self.mask >> j & 1]
