"""The simulator's truth log: the plant at 100 Hz, streamed to ``truth.csv`` as the run goes.

Rows are buffered and written (formatted as ``np.savetxt(..., fmt="%.17g", delimiter=",")``
formats them, so a completed file is byte for byte what a single write at the end gave) every
FLUSH_ROWS rows or FLUSH_S of wall time, whichever comes first, and on ``close`` (normal end,
SIGINT, SIGTERM): a stopped or killed simulator leaves a file of whole rows, at most FLUSH_S
behind. SIGINT/SIGTERM are held back while a batch is written (no half-written batch, no batch
written twice). Nothing is kept in memory beyond one batch: a session of any length has a flat
footprint. The same rows go to ``truth.ulg`` (``truth_ulog.py``) at the same flush points.
``rows_written`` and ``last_t_s`` go into simulator_summary.json, which the ground
station checks against the file before it computes anything from it
(``ground_station/sitl/recording.py``).

One row every ``DECIMATION`` plant steps (500 Hz / 5 = 100 Hz, the formation rate), taken at
t_k after the step's physical events (faults, payload mass) are applied and before the plant
integrates to t_{k+1}: the same instant as a row of the in-process runner's
``timeseries.csv``. Column names follow that file where the quantity is the same (``r1_n``,
``att1_roll``, ``omega1_3``, ``shaft_power_1``, ``swing``, ``ideal_power_1``, ...), so the
ground station computes the indicators from either. ``truth_columns.txt`` gives each group's
unit and meaning. Frames: NED [m, m/s], ZYX Euler [rad], rotor speeds [rad/s], powers [W],
forces [N].

The swing angle is computed here from the three positions (the simulator does not import the
flight software): zeta = atan2(l . x_H, l . z_H) with l = r_l - (r_1 + r_2) / 2 and x_H, z_H
of Eqs. (3), (5) (the inverse of Eq. (8), Fig. 2), and its rate by differentiating that
expression exactly along the bodies' velocities.
"""
from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
from numba import njit

from simulator.plant import layout
from simulator.plant.atmosphere import isa
from simulator.plant.dynamics import AUX_CABLE_TENSION, AUX_SHAFT_POWER, AUX_THRUST
from contract.frames import quat_to_euler
from simulator.process.truth_ulog import TruthULog
from contract.output_budget import Rotation, part_bytes
from contract.truth_columns import IDEAL_POWER_GROUP, PAYLOAD_GROUPS, ROT as TRUTH_ROT, agent_groups, column_layout

ROT = tuple(str(k) for k in range(1, layout.N_ROTORS + 1))
assert ROT == TRUTH_ROT  # the contract's rotor columns

# group name -> (number of columns, column suffixes, unit, meaning); the groups timeseries.csv
# shares are the contract's (contract/truth_columns.py)
GROUPS = [("t", 1, None, "s", "simulated time t_k = k dt"), ("k", 1, None, "-", "plant step index")]
for _i in (1, 2):
    _g = agent_groups(_i)
    GROUPS += [
        _g["r"], _g["v"], _g["att"],
        (f"q{_i}", 4, ("w", "x", "y", "z"), "-", f"true attitude quaternion of agent {_i}, body FRD -> NED"),
        (f"rate{_i}", 3, ("p", "q", "r"), "rad/s", f"true body rates of agent {_i}, FRD"),
        _g["omega"],
        (f"omega_cmd{_i}", 8, ROT, "rad/s", f"rotor speed commands of agent {_i} held over the step"),
        (f"health{_i}", 8, ROT, "-", f"delivered fraction of each rotor's command of agent {_i} (faults)"),
        _g["shaft_power"], _g["cable_tension"],
    ]
GROUPS += PAYLOAD_GROUPS + [IDEAL_POWER_GROUP]

COLUMN_NAMES, SLICES, N_COLUMNS = column_layout(GROUPS)
FLUSH_ROWS = 500  # rows per batch written (5 s simulated at 100 Hz)
FLUSH_S = 0.5  # s of wall time, longest a recorded row waits for its write
ROW_FORMAT = ",".join(["%.17g"] * N_COLUMNS) + "\n"  # np.savetxt's row format for fmt="%.17g", delimiter=","
HEADER = ",".join(COLUMN_NAMES) + "\n"  # np.savetxt's header line with comments=""
# the kernel's column arithmetic relies on this order of GROUPS
C_VEH = SLICES["r1"].start
VEH_COLS = SLICES["r2"].start - C_VEH
C_PAYLOAD = SLICES["r_l"].start
assert [SLICES[g].start - C_VEH for g in ("v1", "att1", "q1", "rate1", "omega1", "omega_cmd1", "health1",
                                          "shaft_power_1", "cable_tension_1")] == [3, 6, 9, 13, 16, 24, 32, 40, 41]
assert [SLICES[g].start - C_PAYLOAD for g in ("v_l", "payload_mass", "swing", "swing_rate", "ideal_power_1")] \
    == [3, 6, 7, 8, 9] and VEH_COLS == 42 and N_COLUMNS == C_PAYLOAD + 10


@njit(cache=True)
def swing_angle_rate(r1, r2, rl, v1, v2, vl):
    """(zeta [rad], d zeta/dt [rad/s]) from positions (3,) [m] and velocities (3,) [m/s], NED.

    zeta = atan2(a, b), a = l . x_H, b = l . z_H, l = r_l - (r_1 + r_2)/2, gamma = r_1 - r_2,
    x_H = [g_y, -g_x, 0] / beta (Eq. 3), z_H = [-g_x g_z, -g_y g_z, beta^2] / (beta |gamma|)
    (Eq. 5), beta = |gamma_xy| (Eq. 6); the rate is (b a' - a b') / (a^2 + b^2).
    """
    gx, gy, gz = r1[0] - r2[0], r1[1] - r2[1], r1[2] - r2[2]
    hx, hy, hz = v1[0] - v2[0], v1[1] - v2[1], v1[2] - v2[2]
    lx, ly, lz = rl[0] - 0.5 * (r1[0] + r2[0]), rl[1] - 0.5 * (r1[1] + r2[1]), rl[2] - 0.5 * (r1[2] + r2[2])
    mx, my, mz = vl[0] - 0.5 * (v1[0] + v2[0]), vl[1] - 0.5 * (v1[1] + v2[1]), vl[2] - 0.5 * (v1[2] + v2[2])
    b2 = gx * gx + gy * gy
    b2d = 2.0 * (gx * hx + gy * hy)
    beta = math.sqrt(b2)
    betad = 0.5 * b2d / beta
    gam = math.sqrt(b2 + gz * gz)
    gamd = (gx * hx + gy * hy + gz * hz) / gam
    # a = A / beta
    A = lx * gy - ly * gx
    Ad = mx * gy + lx * hy - my * gx - ly * hx
    a = A / beta
    ad = (Ad * beta - A * betad) / b2
    # b = B / D, D = beta gamma
    s = lx * gx + ly * gy
    sd = mx * gx + lx * hx + my * gy + ly * hy
    B = -gz * s + lz * b2
    Bd = -hz * s - gz * sd + mz * b2 + lz * b2d
    D = beta * gam
    Dd = betad * gam + beta * gamd
    b = B / D
    bd = (Bd * D - B * Dd) / (D * D)
    return math.atan2(a, b), (b * ad - a * bd) / (a * a + b * b)


@njit(cache=True)
def fill_row(row, t, k, x, aux, rotor_cmd, health, payload_mass, home_alt, radius):
    """One row (N_COLUMNS,) from the plant state x (48,), its diagnostics aux (2, AUX_SIZE),
    the held commands rotor_cmd (2, 8) [rad/s], health (2, 8), the payload mass [kg], the home
    altitude [m] and the rotor radius [m]."""
    row[0] = t
    row[1] = k
    for i in range(2):
        o = i * layout.VEHICLE_SIZE
        c = C_VEH + i * VEH_COLS
        for j in range(3):
            row[c + j] = x[o + layout.POS + j]
            row[c + 3 + j] = x[o + layout.VEL + j]
            row[c + 13 + j] = x[o + layout.RATE + j]
        e = quat_to_euler(x[o + layout.QUAT:o + layout.QUAT + 4])
        for j in range(3):
            row[c + 6 + j] = e[j]
        for j in range(4):
            row[c + 9 + j] = x[o + layout.QUAT + j]
        for j in range(layout.N_ROTORS):
            row[c + 16 + j] = x[o + layout.ROTOR + j]
            row[c + 24 + j] = rotor_cmd[i, j]
            row[c + 32 + j] = health[i, j]
        row[c + 40] = aux[i, AUX_SHAFT_POWER]
        row[c + 41] = aux[i, AUX_CABLE_TENSION]
    p, v = layout.PAYLOAD_POS, layout.PAYLOAD_VEL
    for j in range(3):
        row[C_PAYLOAD + j] = x[p + j]
        row[C_PAYLOAD + 3 + j] = x[v + j]
    row[C_PAYLOAD + 6] = payload_mass
    o2 = layout.VEHICLE_SIZE
    zeta, zeta_dot = swing_angle_rate(x[layout.POS:layout.POS + 3], x[o2 + layout.POS:o2 + layout.POS + 3],
                                      x[p:p + 3], x[layout.VEL:layout.VEL + 3],
                                      x[o2 + layout.VEL:o2 + layout.VEL + 3], x[v:v + 3])
    row[C_PAYLOAD + 7] = zeta
    row[C_PAYLOAD + 8] = zeta_dot
    # ground_station/inprocess/runner.py: air density at agent 1's altitude; sum over its rotors, in rotor
    # order, of simulator.plant.rotor.ideal_hover_power(max(T, 0), rho, R) = T^1.5 / sqrt(2 rho pi R^2)
    rho = isa(home_alt - x[layout.POS + 2])[0]
    den = math.sqrt(2.0 * rho * math.pi * radius * radius)
    total = 0.0
    for j in range(layout.N_ROTORS):
        thrust = max(aux[0, AUX_THRUST + j], 0.0)
        total += thrust ** 1.5 / den
    row[C_PAYLOAD + 9] = total


class TruthLog:
    """Rows of the plant's truth, streamed to ``out_dir/truth.csv`` in batches (see the module
    docstring); without ``out_dir`` the rows are only counted (the numba warm-up)."""

    def __init__(self, truth, out_dir=None, flush_rows: int = FLUSH_ROWS, flush_s: float = FLUSH_S,
                 clock=time.monotonic, live=None, limit: int | None = None):
        """``live``: an object whose ``row(row)`` sees every row as it is recorded (the live view);
        ``limit``: the served session's output limit [bytes] (``contract/output_budget.py``; None:
        every row kept in one file), of which truth.csv and truth.ulg rotate within their parts."""
        self.live = live
        self.radius = truth.rotor_radius
        self.home_alt = truth.home_alt_m
        self._buf = np.full((flush_rows, N_COLUMNS), np.nan)
        self._row = 0  # rows in the buffer
        self.rows_written = 0  # rows in the file
        self.last_t_s = None  # s, stamp of the last row written
        self._flush_s, self._clock = flush_s, clock
        self._flushed_at = clock()
        self._f = self._ulog = None
        self.path = None
        self.rotation = None
        if out_dir is not None:
            out = Path(out_dir)
            out.mkdir(parents=True, exist_ok=True)
            write_columns(out / "truth_columns.txt")
            self.path = out / "truth.csv"
            self._f = open(self.path, "w")
            self._f.write(HEADER)
            self._f.flush()
            self._ulog = TruthULog(out / "truth.ulg", SLICES)  # the same rows as ULog (truth_ulog.py)
            part = part_bytes(limit, "truth.csv")
            if part is not None:
                part += part_bytes(limit, "truth.ulg")
            self.rotation = Rotation([self.path, out / "truth.ulg"], part)
            self._live_bytes = len(HEADER)  # of the live truth.csv
            self._live_rows = 0

    @property
    def n(self) -> int:
        """Rows recorded (written or waiting in the buffer)."""
        return self.rows_written + self._row

    def record(self, k: int, t: float, plant, rotor_cmd) -> None:
        """Append the row of t_k (call after the step's events, before ``plant.step``);
        rotor_cmd: (2, 8) rad/s, the commands the plant holds over this step."""
        fill_row(self._buf[self._row], float(t), float(k), plant.x, plant.aux, rotor_cmd,
                 plant.health, float(plant.payload_mass), self.home_alt, self.radius)
        if self.live is not None:
            self.live.row(self._buf[self._row])
        self._row += 1
        if self._row == len(self._buf) or self._clock() - self._flushed_at >= self._flush_s:
            self.flush()

    def flush(self) -> None:
        """Write the buffered rows as whole lines and hand them to the OS."""
        self._flushed_at = self._clock()
        if self._row == 0:
            return
        n = self._row
        if self._f is None:
            self.rows_written += n
            self.last_t_s = float(self._buf[n - 1, 0])
            self._row = 0
            return
        text = (ROW_FORMAT * n) % tuple(self._buf[:n].ravel().tolist())
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:  # the write and the count as one step: a signal waits until both are done
            if self.rotation.active and self._live_rows:  # a batch that would overfill the segment opens the next
                live = self._live_bytes + self._ulog._f.tell()
                if self.rotation.due(live + n * live / self._live_rows):
                    self._rotate()
            self._f.write(text)
            self._f.flush()
            self._ulog.write_rows(self._buf[:n])
            self._ulog.flush()
            self.rows_written += n
            self.last_t_s = float(self._buf[n - 1, 0])
            self._row = 0
            self.rotation.note(self.last_t_s, n)
            self._live_bytes += len(text)
            self._live_rows += n
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)

    def _rotate(self) -> None:
        """Close the live truth.csv and truth.ulg, rename them to the next segment (deleting
        the oldest beyond the kept ones, ``output_budget.Rotation``) and start fresh files."""
        self._f.close()
        self._ulog.close()
        self.rotation.rotate()
        self._f = open(self.path, "w")
        self._f.write(HEADER)
        self._f.flush()
        self._live_bytes = len(HEADER)
        self._live_rows = 0
        self._ulog = TruthULog(self.path.parent / "truth.ulg", SLICES)

    @property
    def rows_deleted(self) -> int:
        """Rows recorded and since deleted by the rotation (0 without a limit)."""
        return 0 if self.rotation is None else self.rotation.deleted["records"]

    def close(self) -> None:
        """Write what is buffered and close the file (OSError if the disk refused it)."""
        try:
            self.flush()
        finally:
            if self._f is not None:
                try:
                    if not self._f.closed:
                        self._f.close()
                finally:  # the ULog is closed even when the CSV's last write failed
                    self._ulog.close()
                    self.rotation.close()


def write_columns(path: Path) -> None:
    """``truth_columns.txt``: each column group's columns, unit and meaning."""
    with open(path, "w") as f:
        f.write("column group, columns, unit, meaning\n")
        for g, n, suf, unit, meaning in GROUPS:
            cols = g if n == 1 else " ".join(f"{g}_{s}" for s in suf)
            f.write(f"{g}, {cols}, {unit}, {meaning}\n")


def read_truth_csv(path) -> dict:
    """``truth.csv`` -> column name -> (n,) array (for tests and the ground station)."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.atleast_1d(data[name]) for name in data.dtype.names}
