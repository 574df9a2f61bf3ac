"""Scenario files: the bundled test cases carry the paper's numbers, bad files get clear errors."""
import json

import pytest

from ground_station.scenario import ScenarioError, load_scenario

pytestmark = pytest.mark.unit


def test_tc1_matches_the_paper():
    s = load_scenario("tc1")
    assert s.duration_s == 50.0  # t_m = 50 s fixed (SPEC-NOTES §3)
    assert s.gust.start_s == 5.5 and s.gust.end_s == 8.5 and s.gust.ned_m_s == (0.0, -10.0, 0.0)  # §3
    assert s.turbulence.start_s == 25.0 and s.turbulence.end_s is None  # from 25 s to the end (§3)
    assert s.turbulence.wind_speed_6m_m_s == 5.0 and s.turbulence.direction_deg == 90.0  # Sec. 4.3.1
    f = s.faults[0]
    assert (f.t_s, f.vehicle, f.motor, f.speed_loss) == (28.0, 1, 2, 0.15)  # §3
    assert s.separation_ned_m == (0.0, 10.0, 0.0)  # gamma_bar, Section 4.3


def test_tc2_matches_table_2():
    s = load_scenario("tc2")
    table2 = [((10, 0, -50), 150), ((10, -10, -50), 125), ((-10, 10, -50), 115), ((-10, 0, -50), 105),
              ((-10, -10, -50), 105), ((0, -10, -50), 95), ((0, 0, -50), 95)]  # Table 2
    assert [(w.ned_m, w.payload_mass_kg) for w in s.waypoints] == [(tuple(map(float, p)), m) for p, m in table2]
    assert s.acceptance_radius_m == 0.5 and s.hold_s == 5.0 and s.timeout_s == 60.0  # SPEC-NOTES §5


def _write(tmp_path, doc):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize("path, value, needle", [
    (("wind", "gust", "shape"), "square", "wind.gust.shape"),
    (("payload_mass_kg",), -5.0, "payload_mass_kg"),
    (("faults", 0, "motor"), 9, "faults[0].motor"),
    (("reference", "legs", 0, "to_ned_m"), [1.0, 2.0], "reference.legs[0].to_ned_m"),
    (("duration_s",), "long", "duration_s"),
])
def test_bad_fields_are_named(tmp_path, path, value, needle):
    doc = json.loads(load_scenario.__globals__["resolve"]("tc1").read_text())
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    p = _write(tmp_path, doc)
    with pytest.raises(ScenarioError) as e:
        load_scenario(str(p))
    assert str(p) in str(e.value) and needle in str(e.value)


def test_not_json_and_missing_file(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(str(p))
    with pytest.raises(ScenarioError, match="no such scenario"):
        load_scenario(str(tmp_path / "missing.json"))


def test_scenario_params_must_be_numbers(tmp_path):
    doc = json.loads(open(load_scenario("tc1").path).read())
    doc["params"] = {"MPC_USE_HTE": 1, "MIS_ACC_MODE": 0}
    p = tmp_path / "ok.json"
    p.write_text(json.dumps(doc))
    assert dict(load_scenario(str(p)).params) == {"MPC_USE_HTE": 1.0, "MIS_ACC_MODE": 0.0}
    doc["params"] = {"MPC_USE_HTE": "on"}
    p.write_text(json.dumps(doc))
    with pytest.raises(ScenarioError, match=r"field 'params.MPC_USE_HTE': expected a finite number"):
        load_scenario(str(p))
