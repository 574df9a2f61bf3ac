"""PX4's AUTO modes for the formation as one-item missions (pure).

AUTO.TAKEOFF, AUTO.RTL and AUTO.LAND move the formation's reference as the mission commands
NAV_TAKEOFF, NAV_RETURN_TO_LAUNCH and NAV_LAND do (``executor.py``), from where the reference is
when the mode is set, at the speed the interrupted mission flew (0: the reference steps):

* AUTO.TAKEOFF: straight up (or down) to MIS_TAKEOFF_ALT above home where the formation is (it
  is airborne from the start: PX4's in-air takeoff);
* AUTO.RTL: climb to RTL_RETURN_ALT if lower, fly home, descend to RTL_DESCEND_ALT and hover
  (PX4's RTL with RTL_LAND_DELAY = -1);
* AUTO.LAND: descend to RTL_DESCEND_ALT where the formation is and hover (no touchdown: there
  is no ground model).
"""
from __future__ import annotations

from autopilot.mission.checks import CMD_CHANGE_SPEED, CMD_LAND, CMD_RTL, CMD_TAKEOFF, FRAME_MISSION
from contract.mission_item import MissionItem, f32

FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MODE_COMMANDS = {"AUTO.TAKEOFF": CMD_TAKEOFF, "AUTO.RTL": CMD_RTL, "AUTO.LAND": CMD_LAND}


def mode_items(mode: str, speed_m_s: float, values: dict) -> list[MissionItem]:
    """The items that fly ``mode`` ("AUTO.TAKEOFF" | "AUTO.RTL" | "AUTO.LAND"); ``speed_m_s``:
    the reference speed to keep (> 0: a DO_CHANGE_SPEED first); ``values``: served parameters
    (MIS_TAKEOFF_ALT [m above home])."""
    if mode not in MODE_COMMANDS:
        raise ValueError(f"mode {mode!r}: allowed {', '.join(MODE_COMMANDS)}")
    out = []
    if speed_m_s > 0.0:
        out.append(MissionItem(0, FRAME_MISSION, CMD_CHANGE_SPEED, 1.0, f32(speed_m_s), -1.0, 0.0))
    seq = len(out)
    if mode == "AUTO.TAKEOFF":  # x = y = 0: where the formation is
        out.append(MissionItem(seq, FRAME_GLOBAL_RELATIVE_ALT_INT, CMD_TAKEOFF, z=f32(values["MIS_TAKEOFF_ALT"])))
    else:
        out.append(MissionItem(seq, FRAME_MISSION, MODE_COMMANDS[mode]))
    return out
