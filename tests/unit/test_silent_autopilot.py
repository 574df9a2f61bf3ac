"""The launcher names the autopilot behind a silent HIL link (ground_station/sitl/supervision.py):
a busy-hung autopilot keeps its process state and its Zenoh liveliness, so only the simulator's
link timeout says which one stopped answering."""
from __future__ import annotations

import pytest

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("line, names", [
    ("[sim] FAILED: vehicle 1 (port 4560): no HIL_ACTUATOR_CONTROLS (lockstep) for step 812 (time_usec 1624000) "
     "within 30 s: the link is silent (812 steps, 1.624 s simulated, 40.1 s wall)", ["autopilot1"]),
    ("[sim] FAILED: vehicle 1 (port 4600) and vehicle 2 (port 4601): no HIL_ACTUATOR_CONTROLS (lockstep) for step 5 "
     "(time_usec 10000) within 30 s: the link is silent (5 steps)", ["autopilot1", "autopilot2"]),
    ("[sim] FAILED: vehicle 2 (port 4561): the autopilot read nothing for 30 s (send buffer full) (9 steps)",
     ["autopilot2"]),
    ("[sim] stopped: duration 40 s reached (20000 steps)", []),
])
def test_the_silent_autopilot_is_named_from_the_simulators_end(line, names):
    """A busy-hung autopilot keeps its process state and its Zenoh liveliness; the simulator's
    link timeout names its HIL link (hil_server's and hil_link's words): the launcher blames the
    autopilot behind it (supervision.silent_autopilots), not the simulator that noticed."""
    from ground_station.sitl.supervision import silent_autopilots
    assert silent_autopilots(line) == names
