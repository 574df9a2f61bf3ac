"""The autopilot's flight log: PX4 topics in a ULog file (``logs/vehicle<agent>.ulg``) that
pyulog, Flight Review, PlotJuggler and Foxglove open.

Topics and fields are PX4's (``msg/*.msg`` of PX4-Autopilot: the same names, units and frames;
a subset of each message's fields, those this autopilot has), logged at every formation step
(100 Hz, t_k = the HIL_SENSOR stamp, the simulated time since the start [us]) after the reply
to the simulator, so the lockstep does not wait for the log:

- ``vehicle_local_position``: the EKF's x, y, z [m NED], vx, vy, vz [m/s], ref_lat, ref_lon
  [deg], ref_alt [m AMSL] of the shared origin;
- ``vehicle_attitude``: q [w, x, y, z], body FRD -> NED (Hamilton);
- ``vehicle_angular_velocity``: xyz, the bias-corrected gyro [rad/s FRD];
- ``vehicle_acceleration``: xyz, the bias-corrected specific force (gravity's reaction included,
  -9.81 on z in a hover) [m/s^2 FRD]: the step's last accelerometer sample minus the EKF's
  accelerometer bias, as the estimator integrates it (PX4 low-pass filters it, IMU_ACCEL_CUTOFF);
- ``sensor_combined``: gyro_rad [rad/s], accelerometer_m_s2 [m/s^2] (FRD, as sampled);
- ``vehicle_attitude_setpoint``: roll_body, pitch_body, yaw_body [rad], q_d, thrust_body
  (normalised by the maximum collective thrust, z negative up);
- ``vehicle_rates_setpoint``: roll, pitch, yaw [rad/s], thrust_body;
- ``vehicle_thrust_setpoint``: xyz, the collective thrust into the allocation, normalised by the
  maximum collective thrust [-1, 1], body FRD (z negative up; x, y 0 for a multirotor);
- ``actuator_motors``: control [0, 1] of the 8 motors (NaN: no motor, as PX4 marks unused);
- ``hover_thrust_estimate``: PX4's mc_hover_thrust_estimator fields;
- ``vehicle_gps_position`` (PX4's sensor_gps), when a GNSS sample came that step:
  latitude_deg, longitude_deg, altitude_msl_m, eph, epv [m], vel_n_m_s, vel_e_m_s, vel_d_m_s
  [m/s], fix_type, satellites_used;
- ``vehicle_status``: arming_state (1 disarmed, 2 armed), nav_state (3 AUTO_MISSION, 4
  AUTO_LOITER = HOLD), failsafe (the position-hold fallback), system_id, hil_state 1;
- ours (``formation_msgs.py``, declared in PX4's msg syntax): ``formation_setpoint`` (the
  formation Setpoint applied and what the vehicle flies from it), ``formation_l1_estimate``
  (its L1 part), ``formation_swing_estimate`` (the formation node's zeta, zeta_dot) and, on
  vehicle 1, ``formation_reference`` (the Reference its mission builds).

The parameters (every served one, as float, PX4's type for non-integers) are in the header and
changes are logged; every STATUSTEXT the vehicle sends is a logged string at its MAVLink
severity (the same 0 EMERG .. 7 DEBUG scale as ULog's levels), and every mission event (item
reached, timed out, finished, payload mass) is a logged INFO string "mission: item N: reached"
at its step, from which the SITL writes the same events.txt lines as ``slung run``. Records are written whole; the
file is flushed at most every FLUSH_S of wall time and on close.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from autopilot.control.rate_control import D_QSP, D_RATESP, D_THRUST
from contract.frames import quat_to_euler
from autopilot.processes.formation_msgs import MSGS as FORMATION_MSGS
from contract.output_budget import Rotation, limit_from_env, part_bytes
from contract.ulog import ULogWriter, msg_constants, msg_fields

FLUSH_S = 0.5  # s of wall time between two flushes of the file
NAN = float("nan")
N_MOTORS = 8  # of actuator_motors' 12 controls

# topic -> fields (ULog types; PX4's names and units, see the module docstring)
TOPICS = {
    "vehicle_local_position": ("uint64_t timestamp", "uint64_t timestamp_sample", "bool xy_valid", "bool z_valid",
                               "bool v_xy_valid", "bool v_z_valid", "float x", "float y", "float z", "float vx",
                               "float vy", "float vz", "float heading", "bool xy_global", "bool z_global",
                               "double ref_lat", "double ref_lon", "float ref_alt"),
    "vehicle_attitude": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[4] q"),
    "vehicle_angular_velocity": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[3] xyz"),
    "vehicle_acceleration": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[3] xyz"),
    "sensor_combined": ("uint64_t timestamp", "float[3] gyro_rad", "uint32_t gyro_integral_dt",
                        "int32_t accelerometer_timestamp_relative", "float[3] accelerometer_m_s2",
                        "uint32_t accelerometer_integral_dt"),
    "vehicle_attitude_setpoint": ("uint64_t timestamp", "float roll_body", "float pitch_body", "float yaw_body",
                                  "float[4] q_d", "float[3] thrust_body"),
    "vehicle_rates_setpoint": ("uint64_t timestamp", "float roll", "float pitch", "float yaw", "float[3] thrust_body"),
    "vehicle_thrust_setpoint": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[3] xyz"),
    "actuator_motors": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[12] control"),
    "hover_thrust_estimate": ("uint64_t timestamp", "uint64_t timestamp_sample", "float hover_thrust",
                              "float hover_thrust_var", "float accel_innov", "float accel_innov_var",
                              "float accel_innov_test_ratio", "float accel_noise_var", "bool valid"),
    "vehicle_gps_position": ("uint64_t timestamp", "double latitude_deg", "double longitude_deg",
                             "double altitude_msl_m", "float eph", "float epv", "float vel_n_m_s", "float vel_e_m_s",
                             "float vel_d_m_s", "bool vel_ned_valid", "uint8_t fix_type", "uint8_t satellites_used"),
    "vehicle_status": ("uint64_t timestamp", "uint8_t arming_state", "uint8_t nav_state", "bool failsafe",
                       "uint8_t system_id", "uint8_t component_id", "uint8_t vehicle_type", "uint8_t hil_state"),
    # ours: formation_msgs.py (PX4's msg syntax)
    **{name: msg_fields(name, text) for name, text in FORMATION_MSGS.items()},
}
VEHICLE_1_ONLY = ("formation_reference",)  # vehicle 1 runs the mission and builds the Reference
MODE_NONE = msg_constants(FORMATION_MSGS["formation_setpoint"])["MODE_NONE"]  # mode without a setpoint
NAV_STATE = {"AUTO.MISSION": 3, "HOLD": 4}  # PX4 vehicle_status NAVIGATION_STATE_*
MISSION_EVENT_PREFIX = "mission: "  # logged strings of mission events (the SITL's events.txt reads them)


class FlightLog:
    """``FlightLog(path, sysid, params, home)`` then ``step(node, t_us)`` every formation step,
    ``statustext``/``param`` as they happen, ``close()`` at the end."""

    def __init__(self, path: str | Path, sysid: int, params: dict, home_deg: tuple, max_thrust_n: float,
                 clock=time.monotonic, limit: int | None = None):
        """``limit``: a served session's output limit [bytes] (``contract/output_budget.py``):
        the log rotates within its part (``autopilot<i>.<n>.ulg``, each a whole ULog)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.sysid = sysid
        self.home = tuple(float(c) for c in home_deg)  # lat [deg], lon [deg], alt [m AMSL]
        self.max_thrust = float(max_thrust_n)
        self._clock = clock
        self._flushed = clock()
        self.records = 0
        self._params = params
        self.rotation = Rotation([self.path], part_bytes(limit, "autopilot.ulg"))
        self._begin()

    def _begin(self) -> None:
        """Open the file and write the ULog header (formats, info, parameters, subscriptions)."""
        self._f = open(self.path, "wb")
        self._w = w = ULogWriter(self._f, 0)
        sysid, params = self.sysid, self._params
        for name, fields in TOPICS.items():
            w.add_format(name, fields)
        w.info("sys_name", "slung")
        w.info("ver_hw", "SITL_OCTOROTOR")
        w.info("sys_mav_type", 13)  # MAV_TYPE_OCTOROTOR
        w.info("sys_id", sysid)
        for name in sorted(params):
            w.param(name, float(params[name]))
        self._id = {name: w.subscribe(name) for name in TOPICS if sysid == 1 or name not in VEHICLE_1_ONLY}
        self._last_gps = None
        self._controls = [NAN] * 12

    def _write(self, topic: str, values) -> None:
        self._w.write(self._id[topic], values)
        self.records += 1

    def step(self, node, t_us: int) -> None:
        """One formation step's topics from the autopilot ``node`` (``autopilot_node.Node``)."""
        ap, est = node.ap, node.ap.estimator
        t = int(t_us)
        if self.rotation.active and self.rotation.due(self._f.tell()):  # a full segment: the next one
            self._f.close()  # (rotated before a step, so that no segment is left without data)
            self.rotation.rotate()
            self._begin()
        pos, vel, q = est.position.tolist(), est.velocity.tolist(), est.quat.tolist()  # floats: fast to pack
        ok = bool(est.initialised)
        yaw = float(quat_to_euler(est.quat)[2]) if ok else NAN
        self._write("vehicle_local_position", (t, t, ok, ok, ok, ok, *pos, *vel, yaw, True, True, *self.home))
        self._write("vehicle_attitude", (t, t, *q))
        gyro = ap._last_gyro
        self._write("vehicle_angular_velocity", (t, t, *(gyro - est.gyro_bias).tolist()))
        self._write("vehicle_acceleration", (t, t, *(ap._last_accel - est.accel_bias).tolist()))
        self._write("sensor_combined", (t, *gyro.tolist(), 2000, 0, *ap._last_accel.tolist(), 2000))
        diag = ap.inner.diag
        thrust = (0.0, 0.0, -float(diag[D_THRUST]) / self.max_thrust)
        e = quat_to_euler(diag[D_QSP:D_QSP + 4])  # (roll, pitch, yaw) floats
        self._write("vehicle_attitude_setpoint", (t, *e, *diag[D_QSP:D_QSP + 4].tolist(), *thrust))
        self._write("vehicle_rates_setpoint", (t, *diag[D_RATESP:D_RATESP + 3].tolist(), *thrust))
        self._write("vehicle_thrust_setpoint", (t, t, *thrust))
        self._controls[:N_MOTORS] = node.controls[:N_MOTORS].tolist()
        self._write("actuator_motors", (t, t, *self._controls))
        h = ap.hover_thrust_estimate()
        self._write("hover_thrust_estimate", (t, t, h["hover_thrust"], h["hover_thrust_var"], h["accel_innov"],
                                              h["accel_innov_var"], h["accel_innov_test_ratio"],
                                              h["accel_noise_var"], h["valid"]))
        if node.gps is not None and node.gps[0] != self._last_gps:
            self._last_gps = node.gps[0]
            lat, lon, alt, eph, epv, _v, vn, ve, vd, _cog, fix, sats = node.gps[1]
            self._write("vehicle_gps_position", (int(node.gps[0]), lat * 1e-7, lon * 1e-7, alt * 1e-3, eph * 1e-2,
                                                 epv * 1e-2, vn * 1e-2, ve * 1e-2, vd * 1e-2, True, int(fix),
                                                 int(sats)))
        self._write("vehicle_status", (t, 2 if node.armed else 1, NAV_STATE.get(node.mode, 4), bool(node.fallback),
                                       self.sysid, 1, 1, 1))
        self._formation(node, t)
        now = self._clock()
        if now - self._flushed >= FLUSH_S:
            self._f.flush()
            self._flushed = now
        if self.rotation.active:  # a served session's size limit (output_budget.py)
            self.rotation.note(t * 1e-6)

    def _formation(self, node, t: int) -> None:
        """The formation topics (formation_msgs.py) of step t [us]."""
        sp = getattr(node, "last_setpoint", None)
        hold = bool(node.fallback)
        applied = node.ap.a_sp.tolist()
        if sp is None:
            self._write("formation_setpoint", (t, 0, NAN, NAN, NAN, NAN, *applied, MODE_NONE, hold))
            self._write("formation_l1_estimate", (t, 0, 0.0, 0.0, 0.0))
            self._write("formation_swing_estimate", (t, 0, NAN, NAN))
        else:
            ts = int(sp.time_usec)
            self._write("formation_setpoint", (t, ts, *np.asarray(sp.accel).tolist(), float(sp.yaw), *applied,
                                               int(sp.mode), hold))
            self._write("formation_l1_estimate", (t, ts, *np.asarray(sp.l1_accel).tolist()))
            self._write("formation_swing_estimate", (t, ts, *np.asarray(sp.swing).tolist()))
        ref = getattr(node, "last_reference_msg", None)  # the Reference the node encoded this step
        if "formation_reference" in self._id and ref is not None:
            self._write("formation_reference", (t, int(ref.time_usec), *ref.position.tolist(),
                                                *ref.velocity.tolist(), *ref.jump.tolist(),
                                                float(ref.payload_mass_kg), int(ref.mission_index),
                                                bool(ref.finished)))

    def statustext(self, t_us: int, severity: int, text: str) -> None:
        """A STATUSTEXT as a logged string (MAVLink severity 0..7 = ULog level)."""
        level = ("EMERG", "ALERT", "CRIT", "ERR", "WARNING", "NOTICE", "INFO", "DEBUG")[min(max(int(severity), 0), 7)]
        self._w.log(level, int(t_us), text)

    def mission_event(self, t_us: int, ev) -> None:
        """A mission event (``MissionExecutor.update``'s) as a logged INFO string, worded as
        ``slung run``'s events.txt words it (MISSION_EVENT_PREFIX, then "item N: reached" ...)."""
        if ev.kind == "payload_mass":
            text = f"item {ev.seq}: payload mass {ev.value:.0f} kg"
        elif ev.kind in ("reached", "timeout", "finished"):
            text = f"item {ev.seq}: {ev.kind}"
        else:
            return
        self._w.log("INFO", int(t_us), MISSION_EVENT_PREFIX + text)

    def param(self, name: str, value: float) -> None:
        """A parameter changed in flight."""
        self._w.param(name, float(value))

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
            self.rotation.close()


def tap_statustext(gcs, log: FlightLog, clock_us) -> None:
    """Every ``gcs.statustext(severity, text)`` also goes to ``log`` stamped ``clock_us()`` [us]
    (wraps the bound method of this one link object)."""
    send = gcs.statustext

    def statustext(severity: int, text: str) -> None:
        send(severity, text)
        try:
            log.statustext(clock_us(), severity, text)
        except (OSError, ValueError):  # a log that cannot take it never stops the message
            pass

    gcs.statustext = statustext


def home_degrees(origin_rad: tuple) -> tuple:
    """(lat, lon [rad], alt [m]) -> (lat, lon [deg], alt [m]) for vehicle_local_position.ref_*."""
    return math.degrees(origin_rad[0]), math.degrees(origin_rad[1]), float(origin_rad[2])


def open_flight_log(node, path) -> FlightLog | None:
    """The flight log of autopilot ``node`` at ``path`` (None: no log), wired to its STATUSTEXTs
    and parameter changes."""
    if not path:
        return None
    from autopilot.control.control_params import max_collective_thrust
    from contract.timing import STEP_USEC
    log = FlightLog(path, node.agent, node.params.values, home_degrees(node.origin), max_collective_thrust(),
                    limit=limit_from_env())
    tap_statustext(node.gcs, log, lambda: node.steps * STEP_USEC)
    node.params.on_change(log.param)
    return log
