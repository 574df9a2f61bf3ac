"""The nominal model's ``--param`` values (``autopilot/nominal.py``: VEH_*, ROT_*, LOAD_*, ...)
reach the cores that read them (issue 13): the inner loop (mass, inertia, rotor model,
allocation limits, lag, density scaling), the hover-thrust estimator, the formation (trim, linear
model, L1) and the swing estimator; the rates fixed by the lockstep are refused at start with the
reason. Defaults give the very same blocks as before (the nominal runs keep their numbers)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control import control_params as cp
from autopilot.control.vehicle import VehicleAutopilot, vehicle_options
from autopilot.estimation import hover_thrust as hte
from autopilot.formation import live_params
from autopilot.formation.core import FormationNodeCore
from autopilot.formation import swing_estimator as se
from autopilot.nominal import PARAMS as NOMINAL
from autopilot.protocols.param_server import ParamServer

pytestmark = pytest.mark.unit

ORIGIN = (math.radians(45.5026), math.radians(9.156), 122.0)
A_TRIM = np.array([0.0, 0.0, -3.0])  # m/s^2 PX4 kinematic: a hover with a load share


def vehicle(values=None):
    return VehicleAutopilot(0, ORIGIN, A_TRIM, **vehicle_options(ParamServer(values=values).values))


def test_the_inner_loop_takes_the_vehicle_model_given():
    ap = vehicle({"VEH_MASS": 80.0, "VEH_JXX": 12.0, "VEH_JZZ": 21.0, "ROT_KT": 3.6e-3, "ROT_TAU": 0.06,
                  "ROT_OMEGA_MAX": 340.0, "ROT_RHO_COMP": 0.0})
    inn = ap.inner
    t_full = 8 * 3.6e-3 * 340.0 ** 2  # N, n k_T Omega_max^2 (control_params.max_collective_thrust)
    assert inn.acc_cfg[cp.AC_MASS] == 80.0 and inn.acc_cfg[cp.AC_TMAX] == pytest.approx(0.9 * t_full, rel=1e-12)
    assert inn.rate_cfg[cp.RC_J] == 12.0 and inn.rate_cfg[cp.RC_J + 2] == 21.0 and inn.rate_cfg[cp.RC_J + 1] == 10.31
    assert np.all(inn.B[0] == 3.6e-3) and inn.u_max == 340.0 ** 2  # thrust row k_T; the allocation's limit
    assert inn.rotor_tau == 0.06 and ap._rho_comp is False
    assert ap.hte_cfg[hte.HC_TFULL] == pytest.approx(t_full, rel=1e-12)
    assert ap.nominal_hover_thrust == pytest.approx(80.0 * (9.80665 + 3.0), rel=1e-12)  # m (g - a_z)
    ap.set_control_params({"MC_ROLLRATE_P": 40.0})  # a gain in flight keeps the model (was reset to the defaults)
    assert inn.rate_cfg[cp.RC_J] == 12.0 and inn.acc_cfg[cp.AC_TMAX] == pytest.approx(0.9 * t_full, rel=1e-12)
    assert inn.rate_cfg[cp.RC_P] == 40.0


def test_defaults_build_the_same_blocks_as_before():
    """vehicle_options of the default store = the constructor's defaults, bit for bit."""
    a, b = vehicle(), VehicleAutopilot(0, ORIGIN, A_TRIM)
    assert np.array_equal(a._ctl, b._ctl, equal_nan=True) and np.array_equal(a.hte_cfg, b.hte_cfg)  # NaN: omega_prev unset
    v = live_params.formation_values(ParamServer().values, (0.0, 10.0))
    n = FormationNodeCore(1, "l1", v, "dynamic")
    assert np.array_equal(n.swing.prm, se.pack_params(None))  # the swing estimator's defaults


def test_the_swing_estimator_takes_the_payload_and_cable_given():
    v = live_params.formation_values(ParamServer(values={"CABLE_LEN": 12.0, "LOAD_MASS": 150.0,
                                                         "LOAD_CD": 0.8}).values, (0.0, 10.0))
    for agent in (1, 2):
        prm = FormationNodeCore(agent, "l1", v, "dynamic").swing.prm
        assert (prm[se.P_L], prm[se.P_ML], prm[se.P_LCD]) == (12.0, 150.0, 0.8)


# what each nominal parameter reaches: a changed value must change one of these (else a --param
# of it would be served and ignored)
def _footprint(values):
    ap = vehicle(values)
    v = live_params.formation_values(ap_values := ParamServer(values=values).values, (0.0, 10.0))
    n1, n2 = FormationNodeCore(1, "l1", v, "dynamic"), FormationNodeCore(2, "l1", v, "dynamic")
    inn = ap.inner
    return [ap._ctl, ap.hte_cfg, np.array([inn.u_min, inn.u_max, inn.rotor_tau, ap._rho_ref, float(ap._rho_comp)]),
            n1._blk, n2._blk, np.array([ap_values["ROT_KQ"]])]


ACTS_ELSEWHERE = {"FORM_MASS_FF": "read at the payload events by the formation nodes (FORM_MASS_FF)",
                  "FORM_RATE_HZ": "fixed by the lockstep: refused at start (below)",
                  "FORM_GAMMA_X": "the scenario's separation; another --param refused (below)",
                  "FORM_GAMMA_Y": "the scenario's separation; another --param refused (below)"}


@pytest.mark.parametrize("name", sorted(set(NOMINAL) - set(ACTS_ELSEWHERE)))
def test_every_nominal_parameter_reaches_a_core(name):
    spec = NOMINAL[name]
    new = spec.default * 1.1 if spec.default != 0.0 else 0.5 * (spec.minimum + spec.maximum)
    if name == "ROT_RHO_COMP":
        new = 0.0
    new = min(max(new, spec.minimum), spec.maximum)
    base, changed = _footprint(None), _footprint({name: new})
    assert any(a.shape != b.shape or not np.array_equal(a, b, equal_nan=True) for a, b in zip(base, changed)), name


def test_rates_fixed_by_the_lockstep_are_refused_at_start():
    with pytest.raises(ValueError, match="MC_RATE_HZ = 250 Hz: the inner loop runs once per plant step"):
        ParamServer(values={"MC_RATE_HZ": 250.0})
    with pytest.raises(ValueError, match="FORM_RATE_HZ"):
        ParamServer(values={"FORM_RATE_HZ": 50.0})


def test_a_separation_other_than_the_scenarios_is_refused():
    """The formation flies the scenario's separation_ned_m (--separation of the processes): a
    --param FORM_GAMMA_Y naming another is refused (it was served and ignored), the same one taken."""
    with pytest.raises(ValueError, match="FORM_GAMMA_Y = 12 m: the separation is the scenario's"):
        live_params.formation_values(ParamServer(values={"FORM_GAMMA_Y": 12.0}).values, (0.0, 10.0))
    v = live_params.formation_values(ParamServer(values={"FORM_GAMMA_Y": 8.0}).values, (0.0, 8.0))
    assert (v["FORM_GAMMA_X"], v["FORM_GAMMA_Y"]) == (0.0, 8.0)
