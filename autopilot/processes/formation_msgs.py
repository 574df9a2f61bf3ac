"""The formation's own ULog topics, declared once in PX4's msg syntax (as PX4-Autopilot's
``msg/*.msg``: ``<type>[<n>] <name>  # [unit] meaning``; ``contract.ulog.msg_fields`` turns them
into ULog formats). The autopilot logs them from what it has without the formation node: the
formation Setpoint it applies (the acceleration, its L1 part and the node's swing estimate:
``autopilot/protocols/messages.py`` Setpoint) and, on vehicle 1, the Reference its mission
builds (messages.py Reference). ``timestamp`` is t_k, the step the record is logged at;
``timestamp_sample`` the stamp of the message the values come from (the simulated time since
the start [us], as the run's time series stamps them: a Setpoint applied at t_k is stamped
t_k - FORM_SP_DELAY x 10 ms). Frames: NED (the mission's local origin), SI units.
"""
from __future__ import annotations

MSGS = {
    # vehicle 1 only (it runs the mission); vehicle 2 follows vehicle 1's Reference
    "formation_reference": """
uint64 timestamp            # [us] t_k
uint64 timestamp_sample     # [us] the Reference's stamp (= t_k)
float32[3] position         # [m] NED, the reference point r_r
float32[3] velocity         # [m/s] NED, v_r
float32[3] jump             # [m] NED, the step of r_r at this sample (a waypoint switch), else 0
float32 payload_mass_kg     # [kg] the payload mass of the last USER_1 item that fired (0: none yet)
int32 mission_index         # current waypoint (0-based), -1: a trajectory or no mission
bool mission_finished
""",
    "formation_setpoint": """
uint64 timestamp            # [us] t_k, the step the setpoint is applied at
uint64 timestamp_sample     # [us] the formation Setpoint's stamp (t_k - FORM_SP_DELAY T); 0: none
float32[3] accel            # [m/s^2] NED, the formation node's kinematic acceleration setpoint (thrust = m (a - g e_z)), L1 part included; NaN: none
float32 yaw                 # [rad] the yaw setpoint
float32[3] accel_applied    # [m/s^2] NED, what the vehicle flies from it (the position hold's on a fallback)
uint8 mode                  # the Setpoint's mode: 0 L1, 1 baseline, 2 hover (messages.py MODE_*); 255: no setpoint
bool position_hold          # the vehicle holds its position on its own (no setpoint in time, or a hover one)
uint8 MODE_NONE = 255
""",
    "formation_l1_estimate": """
uint64 timestamp            # [us] t_k
uint64 timestamp_sample     # [us] the formation Setpoint's stamp; 0: none
float32[3] accel            # [m/s^2] NED, the L1 layer's output u^(L1)/m in the setpoint (the filtered uncertainty estimate it cancels); 0 for the baseline
""",
    "formation_swing_estimate": """
uint64 timestamp            # [us] t_k
uint64 timestamp_sample     # [us] the formation Setpoint's stamp; 0: none
float32 zeta                # [rad] the formation node's swing angle estimate (the load's rotation about y_H, paper Eq. (8))
float32 zeta_dot            # [rad/s] its rate
""",
}
