"""contract/ulog.py against pyulog, the parser Flight Review and PlotJuggler's ULog loader use:
what is written is what pyulog reads (values, timestamps, parameters, strings), and a log cut
after any whole message still parses (the stop-anywhere promise)."""
import io
import math

import numpy as np
import pytest
from pyulog import ULog

from contract.ulog import ULogError, ULogWriter

pytestmark = pytest.mark.unit


def _log(n=200):
    buf = io.BytesIO()
    w = ULogWriter(buf, start_usec=1_000)
    w.info("sys_name", "slung")
    w.info("ver_sw", "abc123")
    w.param("MPC_USE_HTE", 0)
    w.param("HTE_HT_NOISE", 0.0036)
    w.add_format("vehicle_attitude", ["uint64_t timestamp", "float[4] q", "uint8_t quat_reset_counter",
                                      "uint8_t[7] _padding0"])
    w.add_format("vehicle_local_position", ["uint64_t timestamp", "float x", "float y", "float z", "double t_s"])
    att, pos = w.subscribe("vehicle_attitude"), w.subscribe("vehicle_local_position")
    for k in range(n):
        t = 2_000 * k
        c, s = math.cos(0.001 * k), math.sin(0.001 * k)
        w.write(att, (t, c, 0.0, 0.0, s, k % 256))  # trailing padding not written, as PX4
        if k % 5 == 0:
            w.write(pos, (t, 0.1 * k, -0.2 * k, -10.0, t * 1e-6))
    w.param("MPC_USE_HTE", 1)
    w.log("WARNING", 123_456, "swing estimate dropped")
    w.flush()
    return buf.getvalue()


def test_pyulog_reads_what_was_written():
    u = ULog(io.BytesIO(_log()))
    assert u.start_timestamp == 1_000
    assert u.msg_info_dict["sys_name"] == "slung"
    assert u.initial_parameters["MPC_USE_HTE"] == 0
    assert u.initial_parameters["HTE_HT_NOISE"] == pytest.approx(0.0036, rel=1e-7)  # float32
    assert [c[1:] for c in u.changed_parameters] == [("MPC_USE_HTE", 1)]
    att = u.get_dataset("vehicle_attitude").data
    assert len(att["timestamp"]) == 200 and att["timestamp"][-1] == 2_000 * 199
    np.testing.assert_allclose(att["q[3]"], np.sin(0.001 * np.arange(200)), rtol=0, atol=1e-7)
    assert att["quat_reset_counter"][199] == 199
    pos = u.get_dataset("vehicle_local_position").data
    assert len(pos["timestamp"]) == 40
    np.testing.assert_allclose(pos["x"], 0.1 * np.arange(0, 200, 5), atol=1e-5)
    assert pos["t_s"][-1] == pytest.approx(0.39, abs=1e-12)  # double kept exactly
    (msg,) = u.logged_messages
    assert (msg.log_level_str(), msg.timestamp, msg.message) == ("WARNING", 123_456, "swing estimate dropped")


def test_a_log_cut_after_any_message_parses():
    """A process stopped mid-run leaves whole messages: every prefix that ends on a message
    boundary reads, with as many records as were written before the cut."""
    raw = _log(50)
    cuts, data_before, i, n_data = [], [], 16, 0
    while i < len(raw):
        n_data += raw[i + 2] == ord("D")
        i += 3 + int.from_bytes(raw[i:i + 2], "little")
        cuts.append(i)
        data_before.append(n_data)
    picked = list(range(0, len(cuts), 7)) + [len(cuts) - 1]
    for j in picked:
        u = ULog(io.BytesIO(raw[:cuts[j]]))
        assert sum(len(d.data["timestamp"]) for d in u.data_list) == data_before[j]
    assert data_before[-1] == 50 + 10  # 50 attitudes, 10 positions


@pytest.mark.parametrize("fields, match", [
    (["float x"], "first field must be 'uint64_t timestamp'"),
    (["uint64_t timestamp", "float16 x"], "type 'float16' not one of"),
    (["uint64_t timestamp", "float[0] x"], "array length 0"),
])
def test_bad_formats_are_named(fields, match):
    w = ULogWriter(io.BytesIO(), 0)
    with pytest.raises(ULogError, match=match):
        w.add_format("m", fields)


def test_definitions_after_data_and_short_records_are_refused():
    w = ULogWriter(io.BytesIO(), 0)
    w.add_format("m", ["uint64_t timestamp", "float[3] v"])
    mid = w.subscribe("m")
    with pytest.raises(ULogError, match="definitions section"):
        w.add_format("n", ["uint64_t timestamp"])
    with pytest.raises(ULogError, match="4 values expected"):
        w.write(mid, (0, 1.0, 2.0))
    with pytest.raises(ULogError, match="no such format"):
        w.subscribe("x")


def test_px4_msg_syntax_becomes_ulog_formats():
    """PX4's msg syntax (msg/VehicleAcceleration.msg: ``uint64 timestamp``, ``float32[3] xyz``)
    -> the logger's ULog types (uint64_t, float[3]); constants declare no field and are read by
    name; an unknown type is refused naming the message, the line and the allowed types."""
    from contract.ulog import msg_constants, msg_fields
    text = """
# a comment line
uint64 timestamp   # [us]
float32[3] xyz     # [m/s^2] FRD
uint8 mode
uint8 MODE_NONE = 255
"""
    assert msg_fields("vehicle_acceleration", text) == ("uint64_t timestamp", "float[3] xyz", "uint8_t mode")
    assert msg_constants(text) == {"MODE_NONE": 255}
    with pytest.raises(ULogError, match=r"msg 'm' line 2: type 'float16' not one of"):
        msg_fields("m", "uint64 timestamp\nfloat16 x")


def test_the_formation_msgs_are_ulog_formats():
    """Every formation topic (autopilot/processes/formation_msgs.py) makes a valid format:
    timestamp first, the field counts of its declaration (formation_setpoint: 2 stamps, accel 3,
    yaw, accel_applied 3, mode, position_hold = 11 values)."""
    from autopilot.processes.formation_msgs import MSGS
    from contract.ulog import Format, msg_fields
    fmts = {name: Format(name, msg_fields(name, text)) for name, text in MSGS.items()}
    assert fmts["formation_setpoint"].n_values == 11 and fmts["formation_swing_estimate"].n_values == 4
