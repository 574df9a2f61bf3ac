"""Speed of the multi-process SITL (issue 6): `slung sitl --scenario tc1 --controller l1`.

Starts the five processes as `slung sitl` does, flies the scenario (50 s simulated by default)
and prints the start-up time (processes up and heartbeats seen) separately from the lockstep
run, where the lockstep's wall time goes (the simulator's and the autopilots' loop phases per
step), the CPU of each process, and the real-time factor as 'NN.Nx real time'. For a
function-level profile of each process see benchmarks/profile_sitl.py, for the
cross-process timeline of the steps benchmarks/trace_sitl.py.
``--formation composed`` runs each formation node inside its vehicle's autopilot process
(three processes instead of five, ``slung sitl --formation composed``).
Usage: python benchmarks/bench_sitl.py [--seconds 50] [--port-offset 20] [--formation separate|composed]
"""
import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

from ground_station.scenario import load_scenario
from ground_station.sitl.launcher import run_sitl


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=50.0, help="simulated time [s]")
    ap.add_argument("--scenario", default="tc1")
    ap.add_argument("--port-offset", type=int, default=20)
    ap.add_argument("--formation", choices=("separate", "composed"), default="separate",
                    help="formation nodes as their own processes or composed into the autopilots")
    args = ap.parse_args()
    s = dataclasses.replace(load_scenario(args.scenario), duration_s=args.seconds)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_sitl(s, "l1", 1, Path(tmp), port_offset=args.port_offset, progress=False, formation=args.formation)
        startup = res.startup_s
        total = time.perf_counter() - t0
        summary = json.loads((Path(tmp) / "sim" / "simulator_summary.json").read_text())
        cpu = json.loads((Path(tmp) / "processes.json").read_text())
        e_p_av = res.indicators["e_p_av"]
        logs = {n: (Path(tmp) / "logs" / f"{n}.log").read_text().splitlines() for n in ("autopilot1", "autopilot2")}
        phases = {n: [line for line in lines if "wall us per step" in line] for n, lines in logs.items()}
        # waits that took the wall clock's decision (a fallback that a loaded machine, not the flight, caused)
        waits = sum(1 for lines in logs.values() for line in lines
                    if "no formation setpoint" in line or "silent for" in line or "not there after" in line)
        if args.formation == "separate":
            waits += sum(1 for n in ("formation1", "formation2") for line in
                         (Path(tmp) / "logs" / f"{n}.log").read_text().splitlines()
                         if "silent for" in line or "published again" in line)
    lockstep = summary["wall_s"]
    print(f"formation nodes: {args.formation}; start-up ({len(cpu)} processes, heartbeats): {startup:.2f} s")
    print(f"lockstep: {args.seconds:.0f} s simulated in {lockstep:.2f} s wall; simulator CPU "
          f"{summary['cpu_us_per_step']:.0f} us per step; whole command {total:.1f} s")
    print("simulator's loop, wall us per step: " + ", ".join(f"{k} {v:.0f}" for k, v in summary["wall_us_per_step"].items()))
    print("whole step, wall us, by k mod 5 (0: the formation step): "
          + ", ".join(f"{v:.0f}" for v in summary["wall_us_per_step_by_k_mod_5"]))
    for n, lines in phases.items():
        print(f"{n}'s loop, wall us per HIL step: " + (lines[-1].split("wall us per step: ")[-1] if lines else "-"))
    print("CPU per process over the whole run (user + system, s):")
    for name, c in cpu.items():
        print(f"  {name:12s} {c['user_s'] + c['system_s']:7.2f}")
    print(f"e_p_av {e_p_av!r} m (slung run's for the same cut: the bits do not depend on the mode); "
          f"fallback transitions {res.indicators['fallback_events']}; log lines of waits past a timeout slice {waits}")
    print(f"{args.seconds / lockstep:.1f}x real time")


if __name__ == "__main__":
    main()
