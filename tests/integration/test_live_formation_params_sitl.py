"""Formation, L1 and EKF parameters set in flight over MAVLink act (issue 13), in a real
``slung sitl`` (real processes, UDP, Zenoh): a PARAM_SET of a formation gain to vehicle 1 is
echoed, both formation nodes apply it from the stamp the autopilot states, and the setpoints of
both agents change from that stamp on by exactly what Eq. (27) says (measured in the nodes'
logs, ``logs/formation<a>.msgs``, replayed offline bit for bit); vehicle 2 serves the new
value too; a set the formation cannot fly and a start-only parameter are refused with the
reason and keep the old value; an EKF noise parameter set on vehicle 2 changes its estimator
(ESTIMATOR_STATUS: the posterior position variance after a GNSS fusion is below the new
measurement variance R, P+ = P R / (P + R) < R)."""
from __future__ import annotations

import math
import os
import re
import socket
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from autopilot.formation import live_params  # noqa: E402
from autopilot.formation.core import FormationNodeCore  # noqa: E402
from autopilot.protocols.message_log import read_record  # noqa: E402
from autopilot.protocols.messages import Estimate, Reference, Setpoint  # noqa: E402
from ground_station.inprocess.runner import run_params  # noqa: E402
from ground_station.scenario import load_scenario  # noqa: E402
from tests.integration.conftest import short_scenario  # noqa: E402

pytestmark = pytest.mark.integration

K_NEW = 1.0  # FORM_KDELTA_X: 0.25 (Section 4.3) -> 1.0 1/s^2 (the closed loop stays Hurwitz)
SIGMA_NE = 0.003  # m, EKF_GPS_P_NE: 0.074 (Section 4.1) -> 0.003 m


class Client:
    """A pymavlink ground station on an ephemeral UDP port, talking to both vehicles' GCS links."""

    def __init__(self, ports):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.addr = {i + 1: ("127.0.0.1", ports.local(i)) for i in (0, 1)}

    def send(self, sysid, msg):
        self.sock.sendto(msg.pack(self.mav), self.addr[sysid])

    def recv(self, types, sysid, timeout_s, cond=None):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() in types and m.get_srcSystem() == sysid and (cond is None or cond(m)):
                    return m
        return None

    def hello(self, sysid):
        """A HEARTBEAT: the vehicle sends to every ground station it heard from."""
        self.send(sysid, mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))

    def param_set(self, sysid, name, value, types=("PARAM_VALUE", "PARAM_ERROR")):
        """PARAM_SET (REAL32) -> the PARAM_VALUE or PARAM_ERROR of that name, and the STATUSTEXT
        that came with it (None if none within 1 s)."""
        for _ in range(3):
            self.send(sysid, mav.MAVLink_param_set_message(sysid, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
            r = self.recv(types, sysid, 3.0, cond=lambda m: m.param_id == name)
            if r is not None:
                return r, self.text(sysid, name)
        return None, None

    def text(self, sysid, start):
        """The STATUSTEXT whose first chunk contains ``start``, its chunks joined (MAVLink 2: one
        ``id``, ``chunk_seq`` 0, 1, ...; a chunk under 50 characters ends it), or None."""
        first = self.recv(["STATUSTEXT"], sysid, 1.0, cond=lambda m: start in m.text)
        if first is None or first.id == 0 or len(first.text) < 50:
            return None if first is None else first.text
        parts = [first.text]
        while len(parts[-1]) >= 50:
            m = self.recv(["STATUSTEXT"], sysid, 1.0, cond=lambda m: m.id == first.id)
            if m is None:
                break
            parts.append(m.text)
        return "".join(parts)

    def param_read(self, sysid, name):
        self.send(sysid, mav.MAVLink_param_request_read_message(sysid, 1, name.encode(), -1))
        return self.recv(["PARAM_VALUE"], sysid, 3.0, cond=lambda m: m.param_id == name)


def _replay(log1, log2, values, switch=None):
    """Both formation nodes replayed on node 1's logged inputs (its Estimates and Reference per
    step; node 2 takes node 1's share, as over Zenoh): [(stamp, a_1, a_2)]; ``switch`` = (stamp,
    values): ``live_params.retune`` of both at that stamp, as the nodes' hook does."""
    n1, n2 = FormationNodeCore(1, "l1", values, "dynamic"), FormationNodeCore(2, "l1", values, "dynamic")
    steps = [log1[k:k + 4] for k in range(0, len(log1) - 3, 4)]
    sp2 = {m.time_usec: m for m in log2 if isinstance(m, Setpoint)}
    out = []
    for e1, e2, ref, sp1 in steps:
        assert isinstance(e1, Estimate) and isinstance(ref, Reference) and isinstance(sp1, Setpoint)
        t = e1.time_usec * 1e-6
        if switch is not None and e1.time_usec == switch[0]:
            for n in (n1, n2):
                live_params.retune(n, switch[1], "l1", "dynamic")
        jump = ref.jump if np.any(ref.jump) else None
        a1, _, share = n1.step(t, e1, e2, ref.position, ref.velocity, jump)
        a2, _, _ = n2.step(t, e1, e2, ref.position, ref.velocity, jump, share=share)
        out.append((e1.time_usec, a1, a2, sp1, sp2.get(e1.time_usec), e1, e2, ref))
    return out


def test_formation_and_ekf_parameters_set_in_flight_act(sitl, tmp_path):
    scenario = short_scenario(tmp_path, "tc1", 12.0, "live_params")
    run = sitl(scenario, "live", extra_cli=("--signing", "off", "--speed", "1"))
    g = Client(run.ports)
    try:
        for a in (1, 2):  # the lockstep started (before it, telemetry stamps are wall time since start-up)
            run.wait_for("ready: armed and mission started", 180.0, where=f"autopilot{a}")
        deadline = time.monotonic() + 120.0
        pos = None
        while pos is None and time.monotonic() < deadline:  # in flight: 2 s of simulation time
            for s in (1, 2):
                g.hello(s)
            pos = g.recv(["LOCAL_POSITION_NED"], 1, 1.0, cond=lambda m: 2000 <= m.time_boot_ms <= 4000)
        assert pos is not None, run.stderr()[-3000:]
        # 1. a formation gain: echoed (an acknowledgement is a promise), stated stamp in the log
        r, _ = g.param_set(1, "FORM_KDELTA_X", K_NEW)
        assert r is not None and r.get_type() == "PARAM_VALUE" and r.param_value == pytest.approx(K_NEW, abs=1e-7)
        # 2. a set the formation cannot fly (a pole at 0): the old value echoed, the reason said
        r, text = g.param_set(1, "FORM_KDELTA_Y", 0.0)
        assert r.get_type() == "PARAM_VALUE" and r.param_value == pytest.approx(0.25, abs=1e-7)
        assert text is not None and "refused" in text and "Hurwitz" in text
        # 3. a start-only one: PARAM_ERROR READ_ONLY naming why; the value stays
        r, text = g.param_set(1, "FORM_GAMMA_Y", 12.0)
        assert r.get_type() == "PARAM_ERROR" and r.error == mav.MAV_PARAM_ERROR_READ_ONLY
        assert text is not None and "formation geometry" in text
        assert g.param_read(1, "FORM_GAMMA_Y").param_value == pytest.approx(10.0, abs=1e-6)
        # 4. vehicle 2 serves the value vehicle 1 took (the other autopilot stores it)
        deadline = time.monotonic() + 10.0
        v2 = None
        while time.monotonic() < deadline and (v2 is None or abs(v2.param_value - K_NEW) > 1e-7):
            v2 = g.param_read(2, "FORM_KDELTA_X")
        assert v2 is not None and v2.param_value == pytest.approx(K_NEW, abs=1e-7)
        # 5. an EKF noise parameter of vehicle 2: its estimator's position variance
        before = [g.recv(["ESTIMATOR_STATUS"], 2, 5.0) for _ in range(2)]
        r, _ = g.param_set(2, "EKF_GPS_P_NE", SIGMA_NE)
        assert r is not None and r.param_value == pytest.approx(SIGMA_NE, abs=1e-7)
        t_set = before[-1].time_usec  # us; the stream is 0.5 Hz: the second report after the set
        after = g.recv(["ESTIMATOR_STATUS"], 2, 10.0, cond=lambda m: m.time_usec >= t_set + 3_000_000)
        assert run.wait(240.0) == 0, run.stderr()[-3000:]
    finally:
        g.sock.close()
    # the stamp the autopilot stated, and both nodes applying it there
    m = re.search(r"FORM_KDELTA_X = 1: to the formation nodes from t = ([0-9.]+) s", run.log("autopilot1"))
    assert m, run.log("autopilot1")[-2000:]
    t_s = float(m.group(1))
    for a in (1, 2):
        assert re.search(rf"FORM_KDELTA_X = 1 from autopilot 1 applied at t = {m.group(1)} s\n", run.log(f"formation{a}"))
        assert "FORM_KDELTA_Y" not in run.log(f"formation{a}") and "FORM_GAMMA_Y" not in run.log(f"formation{a}")
    assert "EKF_GPS_P_NE = 0.003: applied to the estimator" in run.log("autopilot2")
    # the setpoints: the replay with the switch at the stated stamp is what the nodes flew, bit for bit
    s = load_scenario(str(scenario))
    values = live_params.formation_values(run_params(s), s.separation_ned_m)
    log1, log2 = read_record(run.out / "logs" / "formation1.msgs"), read_record(run.out / "logs" / "formation2.msgs")
    stamp = round(t_s * 1e6)
    flown = _replay(log1, log2, values, (stamp, dict(values, FORM_KDELTA_X=K_NEW)))
    old = _replay(log1, log2, values)
    k_s = [f[0] for f in flown].index(stamp)
    assert 150 < k_s < len(flown) - 50  # set in flight (after 1.5 s), with steps flown after it
    for f in flown:
        assert np.array_equal(f[1], f[3].accel) and (f[4] is None or np.array_equal(f[2], f[4].accel)), f[0]
    for f, o in zip(flown[:k_s], old[:k_s]):  # before the stamp: the old gain
        assert np.array_equal(f[1], o[1]) and np.array_equal(f[2], o[2])
    # at the stamp: a_i,x moves by dK_delta_x delta_i,x (Eq. (27), a = u / m), y and z unchanged
    _, a1, a2, _, _, e1, e2, ref = flown[k_s]
    d_bar = 0.5 * np.array(s.separation_ned_m)
    for a_new, a_old, e, d in ((a1, old[k_s][1], e1, d_bar), (a2, old[k_s][2], e2, -d_bar)):
        delta_x = d[0] - (e.position[0] - ref.position[0])
        assert a_new[0] - a_old[0] == pytest.approx((K_NEW - 0.25) * delta_x, abs=1e-12)
        assert np.array_equal(a_new[1:], a_old[1:])
    assert max(abs(f[1][0] - o[1][0]) for f, o in zip(flown[k_s:], old[k_s:])) > 1e-3
    # the EKF: after the change the horizontal posterior is below sqrt(2) x the new sigma (Kalman:
    # P+ = P R / (P + R) < R per axis at a fusion; the report comes up to 0.1 s of prediction after
    # the last fusion, which the margin 1.5 covers: measured 1.10 x sqrt(2) sigma = 0.0047 m, from
    # 0.013-0.014 m before with sigma = 0.074 m)
    bound = 1.5 * math.sqrt(2.0) * SIGMA_NE
    assert after.pos_horiz_accuracy < bound < min(m.pos_horiz_accuracy for m in before)
