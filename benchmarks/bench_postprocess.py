"""Time the SITL launcher's post-processing of a run folder, phase by phase, and its peak memory.

    python benchmarks/bench_postprocess.py RUN_DIR [--figures]

RUN_DIR: a ``slung sitl`` output folder (``logs/formation<a>.msgs``, ``sim/truth.csv`` and its
summary). The phases are what ``launcher.run_sitl`` and ``cli.cmd_sitl`` do after the processes
stopped: the formation record (decode the logs), ``setpoints.csv``, the time series
(``series_from_logs``), the fallback counts, ``timeseries.csv``, and (``--figures``) the
figures. Written into a scratch folder; the run folder is only read. Runs with either recording
API (this branch's arrays, or the earlier message-by-message one) so the same logs can be
timed before and after.
"""
from __future__ import annotations

import argparse
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--figures", action="store_true")
    a = ap.parse_args()
    run = Path(a.run_dir)
    from ground_station.sitl import recording
    from ground_station.sitl.reporting import sitl_fallbacks
    rec = recording.Recorder.__new__(recording.Recorder)  # the record of the logs, no Zenoh link
    rec.logs = [run / "logs" / f"formation{i}.msgs" for i in (1, 2)]
    rec._raw, rec._data, rec._closed = [], None, True
    times = {}
    scratch = Path(tempfile.mkdtemp(prefix="postprocess_"))
    try:
        t0 = time.perf_counter()
        data = rec.data
        times["formation record"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        rows = recording.write_setpoints(scratch / "setpoints.csv", rec)
        times["setpoints.csv"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ts = recording.series_from_logs(run / "sim" / "truth.csv", rec)
        times["series_from_logs"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        sitl_fallbacks(data["setpoint"] if isinstance(data, dict) else data, True, {})
        times["fallback counts"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ts.write_csv(scratch / "timeseries.csv")
        times["timeseries.csv"] = time.perf_counter() - t0
        if a.figures:
            from ground_station.reports.figures import write_figures
            from ground_station.scenario import load_scenario
            s = load_scenario("tc1")
            t0 = time.perf_counter()
            write_figures({"l1": ts.arrays()}, s.slots_ned_m, scratch, s.name, ())
            times["figures"] = time.perf_counter() - t0
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"{run}: {ts.n} series rows, {rows} setpoints")
    for k, v in times.items():
        print(f"  {k:18s} {v:8.2f} s")
    print(f"  {'total':18s} {sum(times.values()):8.2f} s; peak RSS {peak:.0f} MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
