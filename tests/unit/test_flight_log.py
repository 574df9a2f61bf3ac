"""autopilot/processes/flight_log.py's header, STATUSTEXT and parameter records, read back by
pyulog (the parser Flight Review and PlotJuggler use); the per-step topics are checked against
the truth in tests/integration/test_sitl_logs.py."""
import pytest
from pyulog import ULog

from autopilot.processes.flight_log import TOPICS, FlightLog, tap_statustext

pytestmark = pytest.mark.unit


class _Link:
    """What tap_statustext wraps: a link object with a statustext(severity, text) method."""

    def __init__(self):
        self.sent = []

    def statustext(self, severity, text):
        self.sent.append((severity, text))


def test_statustext_and_parameters_reach_the_ulog(tmp_path):
    """A STATUSTEXT at MAV_SEVERITY_WARNING (4) is still sent and is logged at ULog level
    WARNING (the same 0..7 syslog scale) with its stamp; the parameters are in the header and a
    change in flight is a changed-parameter record; every topic's format is declared."""
    link = _Link()
    log = FlightLog(tmp_path / "vehicle1.ulg", 1, {"MPC_USE_HTE": 0.0, "FORM_SP_DELAY": 1.0},
                    (45.5026, 9.156, 122.0), 8000.0)
    now = [28_000_000]
    tap_statustext(link, log, lambda: now[0])
    link.statustext(4, "failure injected: motor 1 -30% at t = 28.00 s")
    log.param("MPC_USE_HTE", 1.0)
    log.close()
    assert link.sent == [(4, "failure injected: motor 1 -30% at t = 28.00 s")]
    u = ULog(str(tmp_path / "vehicle1.ulg"))
    (m,) = u.logged_messages
    assert (m.log_level_str(), m.timestamp, m.message) == ("WARNING", 28_000_000, link.sent[0][1])
    assert u.initial_parameters == {"FORM_SP_DELAY": 1.0, "MPC_USE_HTE": 0.0}
    assert [(t, name, v) for t, name, v in u.changed_parameters] == [(0, "MPC_USE_HTE", 1.0)]
    assert set(u.message_formats) == set(TOPICS) and u.msg_info_dict["sys_name"] == "slung"


def test_mission_events_become_slung_runs_event_lines(tmp_path):
    """A reached waypoint and a payload-mass item logged by the flight log are read back by the
    SITL's recording as ``slung run``'s events.txt words them (runner.py: "item N: reached",
    "item N: payload mass M kg"), at their step's time."""
    from types import SimpleNamespace
    from ground_station.sitl.recording import mission_events
    log = FlightLog(tmp_path / "vehicle1.ulg", 1, {}, (45.5, 9.1, 122.0), 8000.0)
    log.mission_event(12_340_000, SimpleNamespace(kind="reached", seq=2, value=0.0))
    log.mission_event(20_000_000, SimpleNamespace(kind="payload_mass", seq=3, value=150.0))
    log.mission_event(21_000_000, SimpleNamespace(kind="current", seq=4, value=0.0))  # not an event line
    log.close()
    assert mission_events(tmp_path / "vehicle1.ulg") == [(12.34, "item 2: reached"),
                                                           (20.0, "item 3: payload mass 150 kg")]
