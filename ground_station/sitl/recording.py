"""What the SITL's ground station records of a run, and how it becomes ``slung run``'s outputs.

:class:`Recorder` follows the mission's Reference live on Zenoh (progress, the mission's end) and
after the run reads the estimates and setpoints the formation nodes logged
(``logs/formation<a>.msgs``, every segment still on disk in a served session with a size limit,
``contract/output_budget.py``) into arrays (:class:`FormationRecord`); ``series_from_logs``
joins them with the simulator's truth log (``sim/truth.csv``, its kept segments) into the time
series of ``slung run``; ``write_setpoints`` writes ``setpoints.csv`` (every formation Setpoint
of the nodes' logs: stamp, agent, mode 0 L1 / 1 BASELINE / 2 HOVER, acceleration and L1 part
[m/s^2], swing [rad, rad/s]). All of it is array work (numpy), a few seconds for 40 simulated
minutes, and memory bounded by what is on disk: in serve mode the Recorder keeps only the
newest SERVE_KEEP References from Zenoh (formation node 1 logs every one it used).
Nothing is computed from an incomplete truth log: ``check_truth`` holds ``sim/truth.csv``
against the row count and last stamp of ``sim/simulator_summary.json`` (the simulator writes it
last, on any stop it survives; rows the rotation deleted are counted there) and raises
:class:`IncompleteOutput` naming the file otherwise.
"""
from __future__ import annotations

import json
import struct
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zenoh
from numba import njit

from autopilot.links.zenoh_link import ROLE_GROUND, ZenohLink
from autopilot.protocols.messages import (TYPE_ESTIMATE, TYPE_L1_SHARE, TYPE_REFERENCE, TYPE_SETPOINT, VERSION, Estimate,
                                          L1Share, MessageError, Reference, Setpoint, key)
from contract.frames import quat_to_euler
from contract.output_budget import kept_files
from ground_station.reports.timeseries import COLUMN_NAMES, SLICES, TimeSeries
from ground_station.sitl.supervision import SitlError

RECORDER_CAPACITY = 1 << 16  # References queued between two polls (50 ms): minutes of traffic at 10x real time
SERVE_KEEP = 60_000  # References a served session keeps from Zenoh (10 simulated minutes at 100 Hz, ~8 MB):
# formation node 1 logs every one it used; these fill in for a node lost (and cover the size limit's window)
_LEN = struct.Struct("<I")
# a message as stored: the header of messages.py then N float64 (little-endian, unaligned)
_N = {TYPE_ESTIMATE: Estimate.N, TYPE_REFERENCE: Reference.N, TYPE_SETPOINT: Setpoint.N, TYPE_L1_SHARE: L1Share.N}
_AGENTS = {TYPE_ESTIMATE: (1, 2), TYPE_SETPOINT: (1, 2), TYPE_REFERENCE: (1,), TYPE_L1_SHARE: (2,)}
_NAMES = {TYPE_ESTIMATE: "Estimate", TYPE_REFERENCE: "Reference", TYPE_SETPOINT: "Setpoint", TYPE_L1_SHARE: "L1Share"}


def _dtype(n: int) -> np.dtype:
    return np.dtype([("ver", "u1"), ("type", "u1"), ("agent", "u1"), ("flags", "u1"), ("seq", "<u4"),
                     ("t", "<u8"), ("v", "<f8", (n,))])


@dataclass
class Messages:
    """Messages of one type by record: agent (m,), flags (m,) (a Setpoint's mode, a Reference's
    finished bit), t (m,) us, values (m, N) float64 in wire order."""
    agent: np.ndarray
    flags: np.ndarray
    t: np.ndarray
    values: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "Messages":
        return cls(np.zeros(0, np.uint8), np.zeros(0, np.uint8), np.zeros(0, np.int64), np.zeros((0, n)))

    @classmethod
    def concat(cls, parts: list, n: int) -> "Messages":
        if not parts:
            return cls.empty(n)
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("agent", "flags", "t", "values")))

    def take(self, idx) -> "Messages":
        return Messages(self.agent[idx], self.flags[idx], self.t[idx], self.values[idx])

    def by_stamp(self, last: bool) -> "Messages":
        """One message per stamp, sorted by stamp: the last logged (``last``) or the first."""
        if last:
            t = self.t[::-1]
            _, i = np.unique(t, return_index=True)
            return self.take(len(t) - 1 - i)
        _, i = np.unique(self.t, return_index=True)
        return self.take(i)


def read_messages(path: Path) -> dict:
    """The messages of one formation log (``message_log.py`` format) as {type: Messages}, in
    the order logged. As ``read_record``: a truncated tail ends the log; a record of unknown
    type, wrong length or version, an agent it may not carry or a non-finite field raises
    MessageError naming the file and the record's byte offset."""
    data = Path(path).read_bytes()
    starts, i, end = [], 0, len(data)
    unpack = _LEN.unpack_from
    while i + 4 <= end:
        (n,) = unpack(data, i)
        if i + 4 + n > end:
            break
        starts.append(i)
        i += 4 + n
    buf = np.frombuffer(data, np.uint8)
    starts = np.asarray(starts, np.int64)
    lengths = buf[starts[:, None] + np.arange(4)].view("<u4").ravel() if len(starts) else np.zeros(0, np.uint32)
    types = buf[starts + 5] if len(starts) else np.zeros(0, np.uint8)
    short = lengths < 2
    if short.any() or not np.isin(types, list(_N)).all():
        k = int(np.nonzero(short | ~np.isin(types, list(_N)))[0][0])
        raise MessageError(f"{path}: record at byte {starts[k]}: unknown message type "
                           f"{None if short[k] else int(types[k])} (allowed {sorted(_N)})")
    out = {}
    for mtype, n in _N.items():
        sel = np.nonzero(types == mtype)[0]
        dt = _dtype(n)
        bad_len = lengths[sel] != dt.itemsize
        if bad_len.any():
            k = sel[np.nonzero(bad_len)[0][0]]
            raise MessageError(f"{path}: record at byte {starts[k]}: {_NAMES[mtype]}: {lengths[k]} bytes, "
                               f"expected {dt.itemsize}")
        rec = buf[(starts[sel] + 4)[:, None] + np.arange(dt.itemsize)].view(dt).ravel() if len(sel) else \
            np.zeros(0, dt)
        vals = rec["v"].astype(np.float64)
        bad = (rec["ver"] != VERSION) | ~np.isin(rec["agent"], _AGENTS[mtype]) | ~np.isfinite(vals).all(axis=1)
        if bad.any():
            k = int(np.nonzero(bad)[0][0])
            r = rec[k]
            why = (f"version {r['ver']} type {mtype}, expected version {VERSION} type {mtype}" if r["ver"] != VERSION
                   else f"agent {r['agent']}, allowed {' or '.join(map(str, _AGENTS[mtype]))}"
                   if r["agent"] not in _AGENTS[mtype] else "non-finite field")
            raise MessageError(f"{path}: record at byte {starts[sel[k]]}: {_NAMES[mtype]}: {why}")
        out[mtype] = Messages(rec["agent"].copy(), rec["flags"].copy(), rec["t"].astype(np.int64), vals)
    return out


@dataclass
class FormationRecord:
    """What a run's formation traffic recorded, as arrays: ``reference`` (one per stamp, the
    first recorded: Zenoh's, then the logs'), ``estimate`` and ``setpoint`` per agent (1, 2;
    one per stamp, the last logged), each sorted by stamp."""
    reference: Messages
    estimate: dict
    setpoint: dict

    def setpoint_modes(self, t_end_s: float | None = None) -> tuple[list, tuple]:
        """(stamps [s], (modes of agent 1, modes of agent 2)) at every stamp either agent has a
        Setpoint (up to t_end_s [s]), a missing one holding the agent's previous mode (0 before
        its first), as ``reporting.sitl_fallbacks`` counts them."""
        stamps = np.union1d(self.setpoint[1].t, self.setpoint[2].t)
        if t_end_s is not None:
            stamps = stamps[stamps * 1e-6 <= t_end_s + 1e-9]
        modes = []
        for i in (1, 2):
            sp = self.setpoint[i]
            j = np.searchsorted(sp.t, stamps, side="right") - 1  # the last setpoint at or before each stamp
            m = np.where(j >= 0, sp.flags[np.maximum(j, 0)] if len(sp.t) else 0, 0).astype(np.int64)
            modes.append(m.tolist())
        return (stamps * 1e-6).tolist(), tuple(modes)


class Recorder:
    """The formation traffic of a run by stamp: the Reference live from Zenoh (progress, the
    mission's end), and after the run the estimates and setpoints from the formation nodes'
    logs (``autopilot/protocols/message_log.py``): listening to every sample on Zenoh would cost the
    two lockstep cores ~10 % of a core.

    Samples queue on Zenoh's side (a FIFO handler: no Python runs on Zenoh's threads) and are
    kept as raw bytes by :meth:`poll` (``keep``: at most that many, the newest; None: all; a
    served session keeps SERVE_KEEP: its memory stays flat); they are decoded once, after the
    run (``data``)."""

    def __init__(self, namespace: str, base_port: int, logs: list[Path], credentials: dict | None = None,
                 keep: int | None = None):
        self.link = ZenohLink(namespace, ROLE_GROUND, base_port, log_prefix="[sitl]", credentials=credentials)
        self.logs = logs
        self._sub = self.link.session.declare_subscriber(key(namespace, "reference"),
                                                         zenoh.handlers.FifoChannel(RECORDER_CAPACITY))
        self._raw = deque(maxlen=keep)  # the newest ``keep`` References (all: None)
        self._data: FormationRecord | None = None
        self._closed = False
        self.latest_reference: Reference | None = None

    def poll(self) -> None:
        """Move the queued References into the raw record; decode the newest (progress)."""
        last = None
        while (sample := self._sub.try_recv()) is not None:
            last = bytes(sample.payload.to_bytes())
            self._raw.append(last)
        if last is not None:
            try:
                self.latest_reference = Reference.decode(last)
            except ValueError:
                pass

    @property
    def data(self) -> FormationRecord:
        """Everything recorded (undecodable Zenoh samples skipped; a missing log, from a node
        that did not end normally, gives no entries)."""
        if self._data is None:
            if not self._closed:
                self.poll()
            self._data = record_from(self._raw, self.logs)
        return self._data

    def close(self):
        if not self._closed:
            self.poll()
            self._closed = True
            self.link.close()


def record_from(raw_references: list, logs: list) -> FormationRecord:
    """The :class:`FormationRecord` of the Zenoh References ``raw_references`` (encoded; those
    that do not decode skipped) and the formation logs ``logs`` (each with its kept segments)."""
    refs = []
    ok = []
    for raw in raw_references:
        try:
            Reference.decode(raw)
        except ValueError:
            continue
        ok.append(raw)
    zenoh_refs = Messages.empty(Reference.N)
    if ok:  # the last sample of a stamp counts (as a dict keyed by stamp kept them)
        rec = np.frombuffer(b"".join(ok), _dtype(Reference.N))
        zenoh_refs = Messages(rec["agent"].copy(), rec["flags"].copy(), rec["t"].astype(np.int64),
                              rec["v"].astype(np.float64)).by_stamp(last=True)
    per = {TYPE_ESTIMATE: [], TYPE_SETPOINT: []}
    for path in logs:
        for seg in kept_files(path):
            if not seg.exists():
                continue
            m = read_messages(seg)
            refs.append(m[TYPE_REFERENCE])
            for t in per:
                per[t].append(m[t])
    est = Messages.concat(per[TYPE_ESTIMATE], Estimate.N)
    sp = Messages.concat(per[TYPE_SETPOINT], Setpoint.N)
    logged_refs = Messages.concat(refs, Reference.N).by_stamp(last=False)  # the first logged of a stamp
    return FormationRecord(
        Messages.concat([zenoh_refs, logged_refs], Reference.N).by_stamp(last=False),  # Zenoh's first
        {i: est.take(est.agent == i).by_stamp(last=True) for i in (1, 2)},
        {i: sp.take(sp.agent == i).by_stamp(last=True) for i in (1, 2)})


_SP_HEAD = "t,agent,mode,a_sp_n,a_sp_e,a_sp_d,a_l1_n,a_l1_e,a_l1_d,swing,swing_rate\n"
_SP_ROW = "%.6f,%d,%d," + ",".join(["%.17g"] * 8) + "\n"
_CHUNK = 20_000  # rows formatted at a time


def write_setpoints(path: Path, rec: Recorder) -> int:
    """``setpoints.csv`` from the record (see the module docstring); returns the row count."""
    sp = rec.data.setpoint
    t = np.concatenate([sp[1].t, sp[2].t])
    agent = np.concatenate([np.full(len(sp[1].t), 1), np.full(len(sp[2].t), 2)])
    order = np.lexsort((agent, t))  # by stamp, then agent
    vals = np.concatenate([sp[1].values, sp[2].values])[order]
    cols = np.column_stack([t[order] * 1e-6, agent[order], np.concatenate([sp[1].flags, sp[2].flags])[order],
                            vals[:, 0:3], vals[:, 4:7], vals[:, 7:9]])
    with path.open("w") as f:
        f.write(_SP_HEAD)
        for a in range(0, len(cols), _CHUNK):
            block = cols[a:a + _CHUNK]
            rows = block.tolist()
            for r in rows:  # agent and mode as integers (%d of a float truncates: they are small integers)
                r[1], r[2] = int(r[1]), int(r[2])
            f.write((_SP_ROW * len(rows)) % tuple(v for r in rows for v in r))
    return len(cols)


def mission_events(ulog_path: Path) -> list:
    """[(t [s], text)] of the mission events autopilot 1 logged (``flight_log.mission_event``),
    in ``slung run``'s words ("item 3: reached"), from every segment kept; [] without the log."""
    from pyulog import ULog
    from autopilot.processes.flight_log import MISSION_EVENT_PREFIX
    out = []
    for path in kept_files(ulog_path):
        if not path.exists():
            continue
        log = ULog(str(path), message_name_filter_list=[])
        out += [(m.timestamp * 1e-6, m.message[len(MISSION_EVENT_PREFIX):]) for m in log.logged_messages
                if m.message.startswith(MISSION_EVENT_PREFIX)]
    return out


class IncompleteOutput(SitlError):
    """An output of the run is missing or shorter than its writer says: nothing is computed from it."""


def check_truth(truth_csv: Path, truth: np.ndarray, t_col: int) -> None:
    """IncompleteOutput unless ``truth`` (the rows read from ``truth_csv`` and its kept
    segments, stamps [s] in column ``t_col``) is every row the simulator's summary beside it
    says it wrote and did not delete (``truth_rows`` - ``truth_rows_deleted``)."""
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
    if rows is not None:
        rows -= summary.get("truth_rows_deleted", 0)
    got_last = float(truth[-1, t_col]) if len(truth) else None
    if rows != len(truth) or (rows and (last is None or got_last is None or abs(got_last - last) > 1e-9)):
        raise IncompleteOutput(f"{where}: {len(truth)} rows up to t = {got_last} s, but the simulator wrote "
                               f"{rows} rows (not deleted by the rotation) up to t = {last} s: the file is "
                               "incomplete")


@njit(cache=True)
def euler_rows(q):
    """(m, 4) unit quaternions -> (m, 3) ZYX Euler angles [rad], each row ``quat_to_euler``'s."""
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        roll, pitch, yaw = quat_to_euler(q[k])
        out[k, 0], out[k, 1], out[k, 2] = roll, pitch, yaw
    return out


def read_truth(truth_csv: Path, columns=None) -> tuple[list, np.ndarray]:
    """(column names, rows (n, len(names))) of the truth log and its kept segments, oldest
    first; ``columns``: only these of the file's (those it has, in its order; the parse of a
    long log is most of the post-processing's time), None: all."""
    names, use, parts = None, None, []
    for path in kept_files(truth_csv):
        if not path.exists():
            raise IncompleteOutput(f"{path.parent.name}/{path.name} is missing (listed in the rotation sidecar)")
        with path.open() as f:
            head = f.readline().strip().split(",")
            if names is None:
                names = head if columns is None else [c for c in head if c in set(columns)]
                use = [head.index(c) for c in names]
                first = head
            if head != first:
                raise IncompleteOutput(f"{path.parent.name}/{path.name}: its columns differ from the first segment's")
            parts.append(np.loadtxt(f, delimiter=",", ndmin=2, usecols=use))
    n = len(names)
    return names, np.concatenate([p.reshape(-1, n) for p in parts]) if parts else np.zeros((0, n))


def series_from_logs(truth_csv: Path, rec: Recorder) -> TimeSeries:
    """The run's time series in ``slung run``'s columns from the truth log and the formation
    record, joined by stamp (IncompleteOutput when the truth log is missing or incomplete,
    ``check_truth``). A served session with a size limit: the rows of the truth kept."""
    if not truth_csv.exists():
        raise IncompleteOutput(f"{truth_csv.parent.name}/{truth_csv.name} is missing: the simulator wrote no "
                               "truth log; no indicators computed")
    names, truth = read_truth(truth_csv, ["t", *COLUMN_NAMES])
    col = {n: j for j, n in enumerate(names)}
    check_truth(truth_csv, truth, col["t"])
    n = len(truth)
    ts = TimeSeries(n)
    out = ts.data
    for g, sl in SLICES.items():
        cols = [c for c in COLUMN_NAMES[sl] if c in col]
        if len(cols) == sl.stop - sl.start:
            out[:, sl] = truth[:, [col[c] for c in cols]]
    t_us = np.round(truth[:, col["t"]] * 1e6).astype(np.int64)
    data = rec.data

    def match(m: Messages):
        """(rows of the series, rows of m) with the same stamp."""
        j = np.searchsorted(m.t, t_us)
        j = np.minimum(j, max(len(m.t) - 1, 0))
        hit = (m.t[j] == t_us) if len(m.t) else np.zeros(n, bool)
        return np.nonzero(hit)[0], j[hit]

    rows, k = match(data.reference)
    v = data.reference.values[k]
    out[rows, SLICES["r_ref"]] = v[:, 0:3]
    out[rows, SLICES["v_ref"]] = v[:, 3:6]
    out[rows, SLICES["wp_index"].start] = np.trunc(v[:, 9])  # int(mission_index)
    for i in (1, 2):
        rows, k = match(data.estimate[i])
        v = data.estimate[i].values[k]
        out[rows, SLICES[f"r{i}_est"]] = v[:, 0:3]
        out[rows, SLICES[f"v{i}_est"]] = v[:, 3:6]
        out[rows, SLICES[f"att{i}_est"]] = euler_rows(np.ascontiguousarray(v[:, 6:10]))
        out[rows, SLICES[f"hover_thrust_{i}"].start] = v[:, 14]
        out[rows, SLICES[f"hte_ratio_{i}"].start] = v[:, 15]
        out[rows, SLICES[f"hte_innov_{i}"].start] = v[:, 16]
        rows, k = match(data.setpoint[i])
        v = data.setpoint[i].values[k]
        out[rows, SLICES[f"a_sp{i}"]] = v[:, 0:3]
        out[rows, SLICES[f"a_l1_{i}"]] = v[:, 4:7]
        if i == 1:
            out[rows, SLICES["swing_est"].start] = v[:, 7]
            out[rows, SLICES["swing_rate_est"].start] = v[:, 8]
    ts.n = n
    return ts
