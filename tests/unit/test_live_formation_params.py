"""Formation, L1 and EKF parameters acting in flight (issue 13): the retune of a formation node's
cores, the ParamUpdate message, the order updates are applied in, the checks that refuse a set
the formation cannot fly, the estimator's parameter written in place."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from autopilot.estimation import estimator_params
from autopilot.estimation.estimator import Estimator
from autopilot.formation import live_params
from autopilot.formation.core import FormationNodeCore
from autopilot.links import zenoh_auth
from autopilot.nominal import LIVE_FORMATION, PARAMS as NOMINAL
from autopilot.protocols.messages import PARAM_SLOTS, Estimate, MessageError, ParamUpdate, key
from autopilot.protocols.param_server import RUNTIME_PARAMS, ParamRefused, ParamServer, start_only_reason
from contract.timing import PERIOD_USEC

pytestmark = pytest.mark.unit

VALUES = live_params.formation_values(ParamServer().values, (0.0, 10.0))  # the nodes' start values (tc1)
G = np.array([0.0, 10.0, 0.0])
REF = np.array([0.0, 0.0, -20.0])


def estimates(k: int):
    """Both agents' Estimates of formation step k: near the slots, a slow deterministic drift
    (so the errors delta, eps of Eq. (27) are not zero) and the hover specific force."""
    t = 0.01 * k
    off = np.array([0.3 * math.sin(0.7 * t), -0.2 * math.cos(0.5 * t), 0.1 * math.sin(0.3 * t)])
    vel = np.array([0.21 * math.cos(0.7 * t), 0.1 * math.sin(0.5 * t), 0.03 * math.cos(0.3 * t)])
    q, f = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, -9.80665 * 1.7])
    e1 = Estimate(1, k * PERIOD_USEC, REF + 0.5 * G + off, vel, q, f, 1167.0)
    e2 = Estimate(2, k * PERIOD_USEC, REF - 0.5 * G - 0.5 * off, -0.5 * vel, q, f, 1167.0)
    return e1, e2


def fly(node1, node2, steps, switch=None):
    """(steps, 2, 3) setpoints a_1, a_2 of the two nodes; switch = (k, values): retune both at step k."""
    out = np.zeros((steps, 2, 3))
    for k in range(steps):
        if switch is not None and k == switch[0]:
            for n in (node1, node2):
                live_params.retune(n, switch[1], "l1", "dynamic")
        e1, e2 = estimates(k)
        a1, _, share = node1.step(0.01 * k, e1, e2, REF, np.zeros(3))
        a2, _, _ = node2.step(0.01 * k, e1, e2, REF, np.zeros(3), share=share)
        out[k] = a1, a2
    return out


def nodes(values=VALUES):
    return FormationNodeCore(1, "l1", values, "dynamic"), FormationNodeCore(2, "l1", values, "dynamic")


def test_a_retune_before_the_first_step_is_a_node_built_with_the_new_gains():
    """retune copies everything the kernel reads: retuned at step 0, the nodes fly bit for bit
    what nodes built with the new gains fly (baseline and L1 matrices together)."""
    new = dict(VALUES, FORM_KDELTA_X=0.5, FORM_KEPS_Y=2.0, L1_FS_K=3.0, L1_LV_TAU_LAT=8.0, L1_UM_ROLLOFF=4.0)
    built = fly(*nodes(new), 60)
    retuned = fly(*nodes(), 60, switch=(0, new))
    assert np.array_equal(built, retuned)
    assert not np.array_equal(built, fly(*nodes(), 60))  # and the new gains do change the flight


def test_a_formation_gain_changes_the_setpoint_from_its_step_by_eq_27():
    """K_delta_x 0.25 -> 1.0 at step 40: identical before; at step 40 agent i's acceleration
    setpoint moves by exactly dK_delta_x delta_x,i (Eq. (27): u = ... + m K_delta delta, a = u / m;
    the L1 force of that step is built from the filter state of the steps before, unchanged),
    y and z unchanged; from then on both nodes fly the new gain."""
    k_s, dk = 40, 0.75
    old = fly(*nodes(), 60)
    new = fly(*nodes(), 60, switch=(k_s, dict(VALUES, FORM_KDELTA_X=0.25 + dk)))
    assert np.array_equal(old[:k_s], new[:k_s])
    e1, e2 = estimates(k_s)
    delta = [0.5 * G[0] - (e1.position[0] - REF[0]), -0.5 * G[0] - (e2.position[0] - REF[0])]  # d_bar_i - (r_i - r_r)
    for i in (0, 1):
        assert new[k_s, i, 0] - old[k_s, i, 0] == pytest.approx(dk * delta[i], abs=1e-12)
        assert abs(delta[i]) > 0.02  # a change that shows
        assert np.array_equal(new[k_s, i, 1:], old[k_s, i, 1:])
    assert np.all(np.abs(new[k_s + 1:] - old[k_s + 1:]).max(axis=(1, 2)) > 0.0)


def test_an_l1_gain_keeps_the_state_and_scales_the_next_output():
    """L1_FS_K k -> 2k at step 30: the forward-swing L1 force of that step is -K (x_D + z) with the
    filter state of the steps before (l1_adaptive: u(k) = Cc s(k)), so it doubles exactly (the
    state is kept: a bumpless retune, not a restart from rest)."""
    n1, n2 = nodes()
    k_s = 30
    for k in range(k_s):
        e1, e2 = estimates(k)
        _, l1_old, _ = n1.step(0.01 * k, e1, e2, REF, np.zeros(3))
    fs = n1.core.channels[0]
    u_before = -(np.diag([1.5, 1.5]) @ (fs.s[:2] + fs.s[-2:]))  # what step k_s outputs with K = 1.5
    live_params.retune(n1, dict(VALUES, L1_FS_K=3.0), "l1", "dynamic")
    e1, e2 = estimates(k_s)
    _, l1, share = n1.step(0.01 * k_s, e1, e2, REF, np.zeros(3))
    assert abs(u_before[0]) > 1e-3
    assert l1[0] == pytest.approx(2.0 * u_before[0], rel=1e-12) and share[0] == pytest.approx(2.0 * u_before[1], rel=1e-12)


def test_sets_the_formation_cannot_fly_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="not Hurwitz"):
        live_params.check(dict(VALUES, FORM_KDELTA_X=0.0))  # no position restoring force: a pole at 0
    with pytest.raises(ValueError, match="positive"):
        live_params.check(dict(VALUES, L1_FS_K=0.0))  # L1Channel: K = diag(k), k > 0
    live_params.check(dict(VALUES, FORM_KDELTA_X=1.0))  # a flyable one passes


def test_param_update_round_trip_and_bad_masks():
    v = np.zeros(PARAM_SLOTS)
    v[3] = 2.5
    u = ParamUpdate(2, 120000, 1 << 3, v, 7)
    d = ParamUpdate.decode(u.encode())
    assert (d.agent, d.time_usec, d.mask, d.seq) == (2, 120000, 8, 7) and d.items(LIVE_FORMATION) == [("FORM_KEPS_X", 2.5)]
    bad = bytearray(u.encode())
    bad[16:24] = np.float64(0.5).tobytes()  # the mask field (after the 16-byte header) not whole
    with pytest.raises(MessageError, match="mask"):
        ParamUpdate.decode(bytes(bad))
    with pytest.raises(MessageError, match="agent"):
        ParamUpdate.decode(ParamUpdate(1, 0, 1).encode().replace(b"\x05\x01", b"\x05\x03", 1))
    assert key("ns", "param_update", 1) == "slung/v2/ns/param_update/1"


def test_updates_apply_at_their_stamp_in_stamp_agent_order():
    """Two autopilots set FORM_KEPS_X for the same stamp: both nodes apply agent 1's then agent 2's
    (agent 2's stands), not before the stamp; a late one is applied at once and says so."""
    live = live_params.LiveFormation(VALUES, "l1", "dynamic")
    n1, _ = nodes()
    out1, out2 = live_params.Outbox(1), live_params.Outbox(2)
    live.offer(out2.add("FORM_KEPS_X", 2.0, 30000))
    live.offer(out1.add("FORM_KEPS_X", 1.0, 30000))
    assert live.apply_due(n1, 20000) == [] and live.values["FORM_KEPS_X"] == 1.5
    lines = live.apply_due(n1, 30000)
    assert live.values["FORM_KEPS_X"] == 2.0 and n1.core.gains.k_eps[0] == 2.0 and len(lines) == 2
    assert "from autopilot 2 applied at t = 0.03 s" in lines[1]
    live.offer(out1.add("L1_FS_TAU", 12.0, 30000))  # stamp 0.03 s reaching a node at 0.05 s
    assert "0.02 s late" in live.apply_due(n1, 50000)[0]
    m = out1.add("FORM_KDELTA_Y", 0.5, 60000)
    m2 = out1.add("FORM_KEPS_Z", 1.0, 60000)  # the same stamp: one message holds both
    assert m is m2 and m2.items(LIVE_FORMATION) == [("FORM_KDELTA_Y", 0.5), ("FORM_KEPS_Z", 1.0)]


def test_mass_feed_forward_off_in_flight_restores_the_load_mass_trim():
    live = live_params.LiveFormation(dict(VALUES, FORM_MASS_FF=1.0), "l1", "dynamic")
    n1, _ = nodes(dict(VALUES, FORM_MASS_FF=1.0))
    trim0 = n1.core.fp.copy()
    n1.set_payload_mass(150.0)
    assert live.mass_ff and not np.array_equal(n1.core.fp, trim0)
    live.offer(live_params.Outbox(1).add("FORM_MASS_FF", 0.0, 0))
    live.apply_due(n1, 0)
    assert not live.mass_ff and n1.trim_payload_mass == NOMINAL["LOAD_MASS"].default
    assert np.array_equal(n1.core.fp, trim0)  # Eq. (22) for LOAD_MASS, bit for bit


def test_param_server_refuses_what_a_check_refuses_and_names_start_only_reasons():
    server = ParamServer()
    seen = []
    server.on_change(lambda n, v: seen.append((n, v)))

    def check(name, value):
        values = dict(VALUES, **{name: value}) if name in LIVE_FORMATION else None
        if values is not None:
            try:
                live_params.check(values)
            except ValueError as e:
                raise ParamRefused(f"{name} {value:g} refused: {e}") from None
    server.add_check(check)
    gcs = mavlink.MAVLink(None, 255, 190)
    parser = mavlink.MAVLink(None)

    def send(name, value):
        m = parser.parse_buffer(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value,
                                                                  mavlink.MAV_PARAM_TYPE_REAL32).pack(gcs))[0]
        return server.handle(m, 0)  # whole texts (the GCS link sends a long one as chunks)
    r = send("FORM_KDELTA_X", 0.0)
    assert [m.get_type() for m in r] == ["PARAM_VALUE", "STATUSTEXT"]
    assert r[0].param_value == pytest.approx(0.25) and "Hurwitz" in r[1].text and seen == []
    r = send("FORM_KDELTA_X", 1.0)
    assert [m.get_type() for m in r] == ["PARAM_VALUE"] and seen == [("FORM_KDELTA_X", 1.0)]
    assert np.frombuffer(np.float32(r[0].param_value).tobytes(), np.float32)[0] == 1.0
    assert r[0].param_index == server.names.index("FORM_KDELTA_X") and r[0].param_count == len(server.names)
    r = send("FORM_GAMMA_Y", 12.0)
    assert r[0].get_type() == "PARAM_ERROR" and r[0].error == mavlink.MAV_PARAM_ERROR_READ_ONLY
    assert "formation geometry" in r[1].text and server.get("FORM_GAMMA_Y") == 10.0
    assert "nominal model" in start_only_reason("VEH_MASS") and "initial EKF" in start_only_reason("EKF_INIT_ATT")
    assert set(LIVE_FORMATION) <= RUNTIME_PARAMS and estimator_params.LIVE <= RUNTIME_PARAMS
    assert not {"FORM_GAMMA_X", "FORM_GAMMA_Y", "FORM_RATE_HZ", "VEH_MASS", "EKF_INIT_ATT"} & RUNTIME_PARAMS


def test_estimator_parameter_is_written_in_place():
    est = Estimator()
    prm = est.prm
    est.set_param("EKF_GPS_P_NE", 2.0)
    assert est.prm is prm and prm[estimator_params.P_GPS_P_NE] == 2.0
    with pytest.raises(ValueError, match="allowed range"):
        est.set_param("EKF_GPS_P_NE", 1e6)
    assert prm[estimator_params.P_GPS_P_NE] == 2.0


def test_only_each_autopilot_may_put_its_own_updates():
    """zenoh_auth: the ACL of every peer denies a put on param_update/1 from anyone but autopilot 1."""
    acl = zenoh_auth.access_control("ns")
    denied = {r["id"]: r["key_exprs"] for r in acl["rules"] if r["id"].endswith("_puts")}
    k1, k2 = key("ns", "param_update", 1), key("ns", "param_update", 2)
    assert k1 not in denied["not_autopilot1_puts"] and k1 in denied["not_autopilot2_puts"]
    assert k2 in denied["not_autopilot1_puts"] and k2 not in denied["not_autopilot2_puts"]
    assert all(k1 in denied[f"not_{n}_puts"] and k2 in denied[f"not_{n}_puts"]
               for n in ("formation1", "formation2", "ground"))
