"""MAVSDK-Python's mission plugin (not mission_raw) against ``slung sitl --scenario tc1 --serve
--signing off`` (issue 13): the unmodified client sets PX4's cruise speed MPC_XY_CRUISE with its
param plugin, uploads a two-waypoint plan with ``Mission.upload_mission`` (MAVSDK turns it into
MISSION_ITEM_INTs in GLOBAL_RELATIVE_ALT_INT), starts it and sees its progress
(``mission_progress``: item 0 current, then item 1 once 0 is reached) and its
``is_mission_finished`` turn True after the vehicle's "mission finished" (MISSION_CURRENT's
mission_state COMPLETE, as PX4 sends it; MAVSDK's mission_impl reads that state)."""
from __future__ import annotations

import math
import re
import time
from pathlib import Path

import pytest

from ground_station.missions.mission_build import default_home
from tests.integration.conftest import SitlRun, free_offset

pytestmark = pytest.mark.integration

EARTH_R = 6378137.0  # m, WGS84 equatorial radius: a 5 m offset in degrees (the checks quantise to degE7)


def test_mavsdk_mission_plugin_uploads_starts_and_reports_progress(tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
    from mavsdk.plugins.param import Param
    run = SitlRun(Path("tc1"), tmp_path / "serve", free_offset(), extra_cli=("--serve", "--signing", "off"))
    sdk = None
    try:
        run.wait_for(r"serving: ground stations on udp", 180.0, where="stderr")
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        assert int(sdk.add_any_connection(f"udpin://127.0.0.1:{run.ports.api(0)}")) == 0
        deadline = time.monotonic() + 20.0
        while not sdk.get_systems() and time.monotonic() < deadline:
            time.sleep(0.2)
        system = sdk.get_systems()[0]
        Param(system).set_param_float("MPC_XY_CRUISE", 2.0)  # raises unless echoed
        h = default_home()
        lat0, lon0 = h.lat_e7 * 1e-7, h.lon_e7 * 1e-7

        def at(north_m, east_m):
            return (lat0 + math.degrees(north_m / EARTH_R),
                    lon0 + math.degrees(east_m / (EARTH_R * math.cos(math.radians(lat0)))))
        items = [MissionItem(*at(4.0, 0.0), relative_altitude_m=20.0, is_fly_through=False, acceptance_radius_m=1.0),
                 MissionItem(*at(4.0, 3.0), relative_altitude_m=20.0, is_fly_through=False, acceptance_radius_m=1.0)]
        mission = Mission(system)
        mission.set_return_to_launch_after_mission(False)
        mission.upload_mission(MissionPlan(items))  # raises MissionError unless ACCEPTED
        run.wait_for(r"mission of 2 items accepted", 10.0, where="autopilot1")
        mission.start_mission()  # PX4: AUTO.MISSION
        progress = []
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            p = mission.mission_progress()
            if not progress or (p.current, p.total) != progress[-1]:
                progress.append((p.current, p.total))
            if (1, 2) in progress:
                break
            time.sleep(0.2)
        assert (0, 2) in progress and (1, 2) in progress, progress
        assert progress.index((0, 2)) < progress.index((1, 2))  # item 0 reached, then item 1 current
        deadline = time.monotonic() + 120.0
        while not mission.is_mission_finished() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert mission.is_mission_finished(), progress
        p = mission.mission_progress()
        assert (p.current, p.total) == (2, 2)  # MAVSDK: current = total once finished
    finally:
        if sdk is not None:
            sdk.destroy()
        run.kill_all()
    log = run.log("autopilot1")
    m = re.search(r"mission of 2 items started at t = ([0-9.]+) s", log)
    assert m, log[-2000:]
