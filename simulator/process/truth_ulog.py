"""The simulator's truth as a ULog file (``sim/truth.ulg``), beside ``truth.csv``: the same rows
(100 Hz, t_k since the start [us]) in PX4's ground-truth topics, one instance per vehicle
(multi_id 0 = agent 1, 1 = agent 2), so that a flight log and the truth open side by side in
PlotJuggler or Flight Review's tools:

- ``vehicle_local_position_groundtruth`` (PX4's VehicleLocalPosition fields): x, y, z [m NED],
  vx, vy, vz [m/s], heading [rad];
- ``vehicle_attitude_groundtruth``: q [w, x, y, z], body FRD -> NED;
- ``vehicle_angular_velocity_groundtruth``: xyz [rad/s FRD];
- ``rotor_groundtruth`` (ours): omega [rad/s] of the 8 rotors, omega_cmd [rad/s] the commands
  held, health [-] the delivered fraction, shaft_power [W], cable_tension [N];
- ``payload_groundtruth`` (ours): position [m NED], velocity [m/s], mass [kg], swing_angle
  [rad], swing_rate [rad/s], ideal_power_1 [W].

Written by ``truth_log.TruthLog`` from the batch it writes to ``truth.csv`` (same stamps, same
flush points: a stopped simulator leaves a valid log of whole records).
"""
from __future__ import annotations

from pathlib import Path

from contract.ulog import ULogWriter

TOPICS = {
    "vehicle_local_position_groundtruth": ("uint64_t timestamp", "uint64_t timestamp_sample", "float x", "float y",
                                           "float z", "float vx", "float vy", "float vz", "float heading"),
    "vehicle_attitude_groundtruth": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[4] q"),
    "vehicle_angular_velocity_groundtruth": ("uint64_t timestamp", "uint64_t timestamp_sample", "float[3] xyz"),
    "rotor_groundtruth": ("uint64_t timestamp", "float[8] omega", "float[8] omega_cmd", "float[8] health",
                          "float shaft_power", "float cable_tension"),
    "payload_groundtruth": ("uint64_t timestamp", "float[3] position", "float[3] velocity", "float mass",
                            "float swing_angle", "float swing_rate", "float ideal_power_1"),
}


class TruthULog:
    """``TruthULog(path, slices)`` then ``write_rows(rows)`` for each batch of truth rows
    ((n, N_COLUMNS) float64, ``truth_log.SLICES`` names the columns), ``close()``."""

    def __init__(self, path: Path, slices: dict, info: dict | None = None):
        self._f = open(path, "wb")
        self._w = w = ULogWriter(self._f, 0)
        self._s = slices
        for name, fields in TOPICS.items():
            w.add_format(name, fields)
        w.info("sys_name", "slung simulator (truth)")
        for k, v in (info or {}).items():
            w.info(k, v)
        self._ids = {}
        for name in ("vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth",
                     "vehicle_angular_velocity_groundtruth", "rotor_groundtruth"):
            for i in (0, 1):
                self._ids[name, i] = w.subscribe(name, i)
        self._ids["payload_groundtruth", 0] = w.subscribe("payload_groundtruth")

    def write_rows(self, rows) -> None:
        s, w, ids = self._s, self._w, self._ids
        for row in rows.tolist():
            t = int(round(row[s["t"].start] * 1e6))
            for i in (0, 1):
                a = i + 1
                r, v = row[s[f"r{a}"]], row[s[f"v{a}"]]
                w.write(ids["vehicle_local_position_groundtruth", i], (t, t, *r, *v, row[s[f"att{a}"]][2]))
                w.write(ids["vehicle_attitude_groundtruth", i], (t, t, *row[s[f"q{a}"]]))
                w.write(ids["vehicle_angular_velocity_groundtruth", i], (t, t, *row[s[f"rate{a}"]]))
                w.write(ids["rotor_groundtruth", i], (t, *row[s[f"omega{a}"]], *row[s[f"omega_cmd{a}"]],
                                                      *row[s[f"health{a}"]], row[s[f"shaft_power_{a}"].start],
                                                      row[s[f"cable_tension_{a}"].start]))
            w.write(ids["payload_groundtruth", 0], (t, *row[s["r_l"]], *row[s["v_l"]], row[s["payload_mass"].start],
                                                    row[s["swing"].start], row[s["swing_rate"].start],
                                                    row[s["ideal_power_1"].start]))

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()
