"""Fuzzing the Zenoh message decoders (``autopilot/protocols/messages.py``; issue 12: hostile
input never crashes).

Each decoder (Estimate, Reference, Setpoint, L1Share, ParamUpdate) gets random bytes, valid messages with a
wrong length, version, type or agent, and valid layouts with NaN / inf / extreme fields.
Property: the only error is the documented ``MessageError`` (a ValueError naming the message and
what was wrong), and what decodes has finite fields and re-encodes to the same bytes.
Derandomized, bounded.
"""
from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.protocols.messages import PARAM_SLOTS, VERSION, Estimate, L1Share, MessageError, ParamUpdate, Reference, Setpoint

FUZZ = settings(max_examples=150, derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow])
HEADER = struct.Struct("<BBBBIQ")  # version, type, agent, flags, seq, time_usec (messages.py)
KINDS = {Estimate: 1, Reference: 2, Setpoint: 3, L1Share: 4, ParamUpdate: 5}  # class -> message type byte
f64 = st.floats()  # NaN, inf, extremes
kinds = st.sampled_from(list(KINDS))


def _layout(cls, version, mtype, agent, flags, seq, t, values) -> bytes:
    return HEADER.pack(version, mtype, agent, flags, seq, t) + np.asarray(values, dtype="<f8").tobytes()


@st.composite
def layouts(draw, cls=None, finite=False):
    """A buffer with the right length for ``cls`` and random header and fields."""
    cls = cls or draw(kinds)
    vals = draw(st.lists(st.floats(allow_nan=False, allow_infinity=False) if finite else f64,
                         min_size=cls.N, max_size=cls.N))
    return cls, _layout(cls, draw(st.sampled_from([VERSION, 0, 1, 3, 255])),
                        draw(st.sampled_from([KINDS[cls], 0, 5, 255]) | st.integers(0, 255)),
                        draw(st.integers(0, 255)), draw(st.integers(0, 255)), draw(st.integers(0, 2 ** 32 - 1)),
                        draw(st.integers(0, 2 ** 64 - 1)), vals)


def _decode(cls, buf):
    """``cls.decode(buf)``: the message, or None for a MessageError; anything else fails."""
    try:
        m = cls.decode(buf)
    except MessageError as e:
        assert cls.__name__ in str(e)  # names the message
        return None
    fields = vars(m) if hasattr(m, "__dict__") else {s: getattr(m, s) for s in type(m).__slots__}
    for v in fields.values():
        if isinstance(v, (float, np.ndarray)):
            assert np.isfinite(v).all(), f"{cls.__name__}: a non-finite field decoded as valid"
    again = m.encode()  # what decodes can be sent on: it re-encodes, and decodes to itself
    assert cls.decode(again).encode() == again
    return m


@FUZZ
@given(cls=kinds, buf=st.binary(max_size=200))
def test_random_bytes_give_a_message_error_or_a_finite_message(cls, buf):
    _decode(cls, buf)


@FUZZ
@given(lay=layouts())
def test_any_header_and_fields_give_a_message_error_or_a_finite_message(lay):
    cls, buf = lay
    m = _decode(cls, buf)
    version, mtype = buf[0], buf[1]
    if version != VERSION or mtype != KINDS[cls]:
        assert m is None  # wrong version or type: refused
    vals = np.frombuffer(buf, dtype="<f8", offset=HEADER.size)
    if not np.isfinite(vals).all():
        assert m is None  # a NaN or inf field: refused


@FUZZ
@given(lay=layouts(finite=True), cut=st.integers(0, 400), extra=st.binary(min_size=1, max_size=16))
def test_a_wrong_length_is_a_message_error(lay, cut, extra):
    cls, buf = lay
    for bad in (buf[:cut % len(buf)], buf + extra):
        with pytest.raises(MessageError, match="bytes, expected"):
            cls.decode(bad)


@FUZZ
@given(cls=kinds, vals=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=17, max_size=17),
       seq=st.integers(0, 2 ** 32 - 1), t=st.integers(0, 2 ** 64 - 1), agent=st.sampled_from([1, 2]))
def test_valid_messages_round_trip(cls, vals, seq, t, agent):
    v = np.array(vals[:cls.N])
    if cls is Estimate:
        m = Estimate(agent, t, v[0:3], v[3:6], v[6:10], v[10:13], v[13], seq, v[14], v[15], v[16])
    elif cls is Reference:
        m = Reference(t, v[0:3], v[3:6], v[6:9], int(np.clip(v[9], -1e15, 1e15)), bool(seq & 1), seq, v[10])
    elif cls is Setpoint:
        m = Setpoint(agent, t, v[0:3], v[3], v[4:7], v[7:9], seq % 3, seq)
    elif cls is L1Share:
        m = L1Share(t, v[0:3], seq)
    else:
        m = ParamUpdate(agent, t, seq & (2 ** PARAM_SLOTS - 1), np.resize(v, PARAM_SLOTS), seq)
    buf = m.encode()
    back = cls.decode(buf)
    assert back.encode() == buf and back.time_usec == t and back.seq == seq


@pytest.mark.parametrize("cls, agent", [(Estimate, 7), (Setpoint, 0), (Reference, 2), (L1Share, 1), (ParamUpdate, 3)])
def test_a_wrong_agent_is_a_message_error(cls, agent):
    """Found by this suite: the agent byte was not checked (an Estimate from agent 7 decoded)."""
    buf = _layout(cls, VERSION, KINDS[cls], agent, 0, 0, 0, np.zeros(cls.N))
    with pytest.raises(MessageError, match=f"agent {agent}, allowed"):
        cls.decode(buf)
