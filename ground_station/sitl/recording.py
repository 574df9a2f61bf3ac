"""What the SITL's ground station records of a run, and how it becomes ``slung run``'s outputs.

:class:`Recorder` follows the mission's Reference live on Zenoh (progress, the mission's end) and
after the run reads the estimates and setpoints the formation nodes logged
(``logs/formation<a>.msgs``); ``series_from_logs`` joins them with the simulator's truth log
(``sim/truth.csv``) into the time series of ``slung run``; ``write_setpoints`` writes
``setpoints.csv`` (every formation Setpoint of the nodes' logs: stamp, agent, mode 0 L1 /
1 BASELINE / 2 HOVER, acceleration and L1 part [m/s^2], swing [rad, rad/s]).
Nothing is computed from an incomplete truth log: ``check_truth`` holds ``sim/truth.csv``
against the row count and last stamp of ``sim/simulator_summary.json`` (the simulator writes it
last, on any stop it survives) and raises :class:`IncompleteOutput` naming the file otherwise.
"""
from __future__ import annotations

from pathlib import Path

import json

import numpy as np
import zenoh

from autopilot.links.zenoh_link import ROLE_GROUND, ZenohLink
from autopilot.protocols.message_log import read_record
from autopilot.protocols.messages import Estimate, Reference, Setpoint, key
from contract.frames import quat_to_euler
from ground_station.reports.timeseries import COLUMN_NAMES, SLICES, TimeSeries
from ground_station.sitl.supervision import SitlError

RECORDER_CAPACITY = 1 << 16  # References queued between two polls (50 ms): minutes of traffic at 10x real time


class Recorder:
    """The formation traffic of a run by stamp: the Reference live from Zenoh (progress, the
    mission's end), and after the run the estimates and setpoints from the formation nodes'
    logs (``autopilot/protocols/message_log.py``): listening to every sample on Zenoh would cost the
    two lockstep cores ~10 % of a core.

    Samples queue on Zenoh's side (a FIFO handler: no Python runs on Zenoh's threads) and are
    kept as raw bytes by :meth:`poll`; they are decoded once, after the run (``data``)."""

    def __init__(self, namespace: str, base_port: int, logs: list[Path], credentials: dict | None = None):
        self.link = ZenohLink(namespace, ROLE_GROUND, base_port, log_prefix="[sitl]", credentials=credentials)
        self.logs = logs
        self._sub = self.link.session.declare_subscriber(key(namespace, "reference"),
                                                         zenoh.handlers.FifoChannel(RECORDER_CAPACITY))
        self._raw: list[bytes] = []
        self._data: dict | None = None
        self._closed = False
        self.latest_reference: Reference | None = None

    def poll(self) -> None:
        """Move the queued References into the raw record; decode the newest (progress)."""
        n = len(self._raw)
        while (sample := self._sub.try_recv()) is not None:
            self._raw.append(bytes(sample.payload.to_bytes()))
        if len(self._raw) > n:
            try:
                self.latest_reference = Reference.decode(self._raw[-1])
            except ValueError:
                pass

    @property
    def data(self) -> dict:
        """{"estimate": {(agent, stamp): Estimate}, "setpoint": {(agent, stamp): Setpoint},
        "reference": {stamp: Reference}} of everything recorded (undecodable samples skipped;
        a missing log, from a node that did not end normally, gives no entries)."""
        if self._data is None:
            if not self._closed:
                self.poll()
            out = {"estimate": {}, "setpoint": {}, "reference": {}}
            for raw in self._raw:
                try:
                    m = Reference.decode(raw)
                except ValueError:
                    continue
                out["reference"][m.time_usec] = m
            for path in self.logs:
                if not path.exists():
                    continue
                for m in read_record(path):
                    if isinstance(m, Reference):
                        out["reference"].setdefault(m.time_usec, m)
                    elif isinstance(m, Estimate):
                        out["estimate"][(m.agent, m.time_usec)] = m
                    elif isinstance(m, Setpoint):
                        out["setpoint"][(m.agent, m.time_usec)] = m
            self._data = out
        return self._data

    def close(self):
        if not self._closed:
            self.poll()
            self._closed = True
            self.link.close()


def write_setpoints(path: Path, rec: Recorder) -> int:
    """``setpoints.csv`` from the record (see the module docstring); returns the row count."""
    rows = sorted(rec.data["setpoint"].values(), key=lambda m: (m.time_usec, m.agent))
    with path.open("w") as f:
        f.write("t,agent,mode,a_sp_n,a_sp_e,a_sp_d,a_l1_n,a_l1_e,a_l1_d,swing,swing_rate\n")
        for m in rows:
            vals = [*m.accel, *m.l1_accel, *m.swing]
            f.write(f"{m.time_usec * 1e-6:.6f},{m.agent},{m.mode}," + ",".join(f"{v:.17g}" for v in vals) + "\n")
    return len(rows)


def mission_events(ulog_path: Path) -> list:
    """[(t [s], text)] of the mission events autopilot 1 logged (``flight_log.mission_event``),
    in ``slung run``'s words ("item 3: reached"); [] without the log."""
    from pyulog import ULog
    from autopilot.processes.flight_log import MISSION_EVENT_PREFIX
    if not ulog_path.exists():
        return []
    log = ULog(str(ulog_path), message_name_filter_list=[])
    return [(m.timestamp * 1e-6, m.message[len(MISSION_EVENT_PREFIX):]) for m in log.logged_messages
            if m.message.startswith(MISSION_EVENT_PREFIX)]


class IncompleteOutput(SitlError):
    """An output of the run is missing or shorter than its writer says: nothing is computed from it."""


def check_truth(truth_csv: Path, truth: np.ndarray, t_col: int) -> None:
    """IncompleteOutput unless ``truth`` (the rows read from ``truth_csv``, stamps [s] in column
    ``t_col``) is every row the simulator's summary beside it says it wrote."""
    summary_path = truth_csv.parent / "simulator_summary.json"
    where = f"{truth_csv.parent.name}/{truth_csv.name}"
    if not summary_path.exists():
        raise IncompleteOutput(f"{truth_csv.parent.name}/simulator_summary.json is missing: the simulator did not "
                               f"complete its outputs (stopped before it could); no indicators computed from "
                               f"{where} ({len(truth)} rows)")
    summary = json.loads(summary_path.read_text())
    if summary.get("outputs_incomplete"):
        raise IncompleteOutput(f"the simulator could not complete {'; '.join(summary['outputs_incomplete'])}")
    rows, last = summary.get("truth_rows"), summary.get("truth_last_t_s")
    got_last = float(truth[-1, t_col]) if len(truth) else None
    if rows != len(truth) or (rows and (last is None or got_last is None or abs(got_last - last) > 1e-9)):
        raise IncompleteOutput(f"{where}: {len(truth)} rows up to t = {got_last} s, but the simulator wrote "
                               f"{rows} rows up to t = {last} s: the file is incomplete")


def series_from_logs(truth_csv: Path, rec: Recorder) -> TimeSeries:
    """The run's time series in ``slung run``'s columns from the truth log and the Zenoh record
    (IncompleteOutput when the truth log is missing or incomplete, ``check_truth``)."""
    if not truth_csv.exists():
        raise IncompleteOutput(f"{truth_csv.parent.name}/{truth_csv.name} is missing: the simulator wrote no "
                               "truth log; no indicators computed")
    names = truth_csv.open().readline().strip().split(",")
    truth = np.loadtxt(truth_csv, delimiter=",", skiprows=1, ndmin=2)
    col = {n: j for j, n in enumerate(names)}
    check_truth(truth_csv, truth, col["t"])
    ts = TimeSeries(len(truth))
    for row in truth:
        t_us = int(round(row[col["t"]] * 1e6))
        out = ts.data[ts.n]
        for g, sl in SLICES.items():
            cols = [c for c in COLUMN_NAMES[sl] if c in col]
            if len(cols) == sl.stop - sl.start:
                out[sl] = [row[col[c]] for c in cols]
        ref = rec.data["reference"].get(t_us)
        if ref is not None:
            out[SLICES["r_ref"]] = ref.position
            out[SLICES["v_ref"]] = ref.velocity
            out[SLICES["wp_index"]] = ref.mission_index
        for i in (1, 2):
            e = rec.data["estimate"].get((i, t_us))
            if e is not None:
                out[SLICES[f"r{i}_est"]] = e.position
                out[SLICES[f"v{i}_est"]] = e.velocity
                out[SLICES[f"att{i}_est"]] = quat_to_euler(np.asarray(e.quat, dtype=np.float64))
                out[SLICES[f"hover_thrust_{i}"]] = e.hover_thrust
                out[SLICES[f"hte_ratio_{i}"]] = e.hte_test_ratio
                out[SLICES[f"hte_innov_{i}"]] = e.hte_innov
            sp = rec.data["setpoint"].get((i, t_us))
            if sp is not None:
                out[SLICES[f"a_sp{i}"]] = sp.accel
                out[SLICES[f"a_l1_{i}"]] = sp.l1_accel
                if i == 1:
                    out[SLICES["swing_est"]], out[SLICES["swing_rate_est"]] = sp.swing
        ts.n += 1
    return ts
