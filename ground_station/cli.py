"""The ``slung`` command line (shared/CLI.md)."""
from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from pathlib import Path

from contract import ports

DEFAULT_SEED = 1


def _out_dir(arg: str | None, label: str) -> Path:
    if arg:
        p = Path(arg)
    else:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        p = Path("runs") / f"{label}-{stamp}"
        n = 1
        while p.exists():
            p = Path("runs") / f"{label}-{stamp}-{n}"
            n += 1
    p.mkdir(parents=True, exist_ok=True)
    return p


def _write_run(res, out: Path) -> None:
    from ground_station.reports.timeseries import TimeSeries
    (out / "indicators.json").write_text(json.dumps(res.indicators, indent=2) + "\n")
    res.series.write_csv(out / "timeseries.csv")
    TimeSeries.write_legend(out / "timeseries_columns.txt")
    (out / "events.txt").write_text("".join(f"{t:9.2f} s  {msg}\n" for t, msg in res.events))


def _speed(text: str) -> float:
    """``--speed X|max``: a sim/wall ratio (checked against the world file's range later); max is 0."""
    return 0.0 if text == "max" else float(text)


def _is_single(name: str) -> bool:
    from ground_station.scenario import resolve
    p = resolve(name)
    try:
        return json.loads(p.read_text()).get("format") == "single-vehicle-scenario"
    except (OSError, ValueError, AttributeError):
        return False


def cmd_run_single(a) -> int:
    """One octarotor without payload (issue 3): hover and an acceleration-setpoint step."""
    import numpy as np
    from ground_station.inprocess.single_vehicle import load_single, run_single
    s = load_single(a.scenario)
    out = _out_dir(a.out, f"{s.name}")
    r = run_single(s, nav=a.nav)
    cols = np.column_stack([r.t, r.position, r.velocity, r.position_est, r.velocity_est, r.accel_sp])
    names = ["t"] + [f"{g}_{c}" for g in ("r1", "v1", "r1_est", "v1_est", "a_sp1") for c in "ned"]
    np.savetxt(out / "timeseries.csv", cols, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    hold = np.array(s.hold_ned_m[0])
    dev = np.linalg.norm(r.position - hold, axis=1)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for j, c in enumerate("NED"):
        ax.plot(r.t, r.position[:, j] - hold[j], label=f"{c} (true)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("offset from the hover point [m]")
    ax.grid(True)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "single_vehicle.png", dpi=110)
    plt.close(fig)
    summary = {"scenario": s.name, "seed": s.seed, "max_offset_m": float(dev.max()),
               "final_offset_m": float(dev[-1]), "wall_s": r.wall_s}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"single vehicle: largest offset from the hover point {dev.max():.3f} m, final {dev[-1]:.3f} m; "
          f"{r.t[-1]:.0f} s simulated in {r.wall_s:.1f} s; outputs in {out}")
    return 0


def cmd_run(a) -> int:
    from ground_station.reports.figures import scenario_marks, write_figures
    from ground_station.reports.tables import indicator_table
    from ground_station.inprocess.runner import run
    from ground_station.scenario import load_scenario
    refused = run_refusals(a)
    if refused:
        raise ValueError("; ".join(refused))
    if _is_single(a.scenario):
        if a.live or a.mcap:
            raise ValueError(f"--scenario {a.scenario}: a single-vehicle scenario; --live and --mcap show the "
                             "two-vehicle formation (its outputs: timeseries.csv, single_vehicle.png)")
        return cmd_run_single(a)
    s = load_scenario(a.scenario)
    out = _out_dir(a.out, f"{s.name}-{a.controller}")
    print(f"slung run: scenario {s.name}, controller {a.controller}, seed {a.seed} -> {out}", file=sys.stderr)
    view = None
    if a.live:  # Foxglove, paced (inprocess/live.py): real time unless --speed says otherwise
        from contract.foxglove_scene import DEFAULT_LIVE_PORT
        from ground_station.inprocess.live import LiveRunView
        view = LiveRunView(DEFAULT_LIVE_PORT if a.live_port is None else a.live_port, s.slots_ned_m,
                           1.0 if a.speed is None else a.speed)
        print(f"slung run: live view on ws://127.0.0.1:{view.port} (Foxglove: Open connection), "
              f"{'unpaced' if view.speed == 0 else f'{view.speed:g}x real time'}", file=sys.stderr, flush=True)
    try:
        res = run(s, a.controller, a.seed, nav=a.nav, swing=a.swing, progress=True, params=_params(a),
                  observer=view.row if view is not None else None)
    finally:
        if view is not None:
            view.close()
            print(view.summary(), file=sys.stderr)
    _write_run(res, out)
    if a.mcap:  # Foxglove (reports/mcap.py), the same file slung sitl --mcap writes
        from ground_station.reports.mcap import write_mcap
        write_mcap(out / "run.mcap", res.series.arrays(), s.slots_ned_m)
    write_figures({a.controller: res.series.arrays()}, s.slots_ned_m, out, s.name, scenario_marks(s))
    print(indicator_table(s.name, {a.controller: res.indicators}))
    sim_t = res.indicators["t_m"]
    print(f"\n{sim_t:.1f} s simulated in {res.wall_s:.1f} s wall ({sim_t / res.wall_s:.1f}x real time); "
          f"outputs in {out}")
    return 0


def run_refusals(a) -> list[str]:
    """What ``slung run`` was asked and does not do, each with the reason (empty: all is honoured)."""
    out = []
    if a.live_port is not None and not (a.live and 0 <= a.live_port <= 65535):
        out.append(f"--live-port {a.live_port}: a port 0..65535 (0: any free one), with --live")
    if a.speed is not None and not a.live:
        out.append(f"--speed {a.speed:g}: paces the run for a live viewer, give it with --live "
                   "(slung run alone runs as fast as it can)")
    if a.speed is not None and not (a.speed >= 0.0 and a.speed != float("inf")):
        out.append(f"--speed {a.speed:g}: a finite sim/wall ratio > 0, or max")
    return out


def _params(a) -> dict:
    """--param NAME=VALUE (repeatable) as {NAME: value}; names and ranges are checked by the run."""
    from autopilot.params import parse_assignments
    return parse_assignments(a.param)


def cmd_compare(a) -> int:
    from ground_station.reports.figures import scenario_marks, write_figures
    from ground_station.reports.tables import indicator_table
    from ground_station.inprocess.runner import run
    from ground_station.scenario import load_scenario
    s = load_scenario(a.scenario)
    out = _out_dir(a.out, f"{s.name}-compare")
    results = {}
    for ctrl in ("baseline", "l1"):
        print(f"slung compare: {s.name} with {ctrl} ...", file=sys.stderr)
        res = run(s, ctrl, a.seed, nav=a.nav, swing=a.swing, progress=True, params=_params(a))
        sub = out / ctrl
        sub.mkdir(exist_ok=True)
        _write_run(res, sub)
        results[ctrl] = res
    write_figures({k: r.series.arrays() for k, r in results.items()}, s.slots_ned_m, out, s.name, scenario_marks(s))
    table = indicator_table(s.name, {k: r.indicators for k, r in results.items()})
    (out / "table.txt").write_text(table + "\n")
    print(table)
    print(f"\noutputs in {out}")
    return 0


def sitl_refusals(a) -> list[str]:
    """What ``slung sitl`` was asked and does not do, each with the reason (empty: all is honoured)."""
    out = []
    if a.nav != "ekf" or a.swing != "estimator":
        out.append(f"--nav {a.nav} --swing {a.swing}: the SITL flies the vehicles' own estimates only "
                   "(the oracle modes are `slung run`'s, for comparison)")
    if a.live_port is not None and not (a.live and 1 <= a.live_port <= 65535):
        out.append(f"--live-port {a.live_port}: a port 1..65535, with --live")
    if a.realtime and a.speed is not None:
        out.append(f"--realtime and --speed {a.speed:g}: give one (--realtime is --speed 1)")
    if a.max_output_mb is not None and not a.serve:
        out.append(f"--max-output-mb {a.max_output_mb:g}: a limit of served sessions (--serve); a run of the "
                   "scenario's duration keeps every output whole")
    if a.max_output_mb is not None and not (a.max_output_mb >= 0 and math.isfinite(a.max_output_mb)):
        out.append(f"--max-output-mb {a.max_output_mb:g}: a size in MB >= 0 (0: no limit)")
    if a.signing == "off" and a.signing_passphrase:
        out.append("--signing off with --signing-passphrase: a passphrase signs; give one of them")
    if ports.offset_problem(a.port_offset):
        out.append(ports.offset_problem(a.port_offset))
    if _is_single(a.scenario):
        out.append(f"--scenario {a.scenario}: a single-vehicle scenario; the SITL flies the two-vehicle "
                   "formation (single-vehicle scenarios: `slung run`)")
    return out


def cmd_world(a) -> int:
    """The simulator's world file of a scenario (what ``slung sitl`` writes as OUT/world.json),
    for a simulator started by hand or in a container (docker/compose.yaml)."""
    from contract.ports import Ports
    from ground_station.scenario import load_scenario
    from ground_station.sitl.launcher import sitl_world
    if ports.offset_problem(a.port_offset):
        print(f"slung world: {ports.offset_problem(a.port_offset)}", file=sys.stderr)
        from contract.exit_codes import EXIT_USAGE
        return EXIT_USAGE
    s = load_scenario(a.scenario)
    duration = None if a.until_signal else s.duration_s
    cfg = sitl_world(s, a.seed, Ports(a.port_offset), duration, a.speed).with_changes(host=a.host)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg.save(out)
    print(f"slung world: scenario {s.name}, seed {a.seed} -> {out} (HIL on {a.host}, "
          f"{'until a signal' if duration is None else f'{duration:g} s'})")
    return 0


def _output_limit(a) -> int | None:
    """The served session's output limit [bytes] (``contract/output_budget.py``): --max-output-mb,
    DEFAULT_LIMIT_MB when serving, 0 none; a run that is not served has none."""
    from contract.output_budget import DEFAULT_LIMIT_MB
    if not a.serve:
        return None
    mb = DEFAULT_LIMIT_MB if a.max_output_mb is None else a.max_output_mb
    return int(mb * 1e6) or None


def cmd_sitl(a) -> int:
    from ground_station.reports.figures import scenario_marks, write_figures
    from ground_station.reports.mcap import write_mcap
    from ground_station.reports.tables import indicator_table
    from ground_station.scenario import load_scenario
    from ground_station.sitl.launcher import run_sitl
    refused = sitl_refusals(a)
    if refused:
        raise ValueError("; ".join(refused))
    s = load_scenario(a.scenario)
    out = _out_dir(a.out, f"{s.name}-{a.controller}-sitl")
    if a.live:  # the simulator reads it (simulator/process/live_view.py); children inherit the environment
        import os
        from contract.foxglove_scene import DEFAULT_LIVE_PORT, LIVE_PORT_ENV
        os.environ[LIVE_PORT_ENV] = str(a.live_port or DEFAULT_LIVE_PORT)
        print(f"slung sitl: live view on ws://127.0.0.1:{os.environ[LIVE_PORT_ENV]} (Foxglove: Open connection)",
              file=sys.stderr)
    speed = 1.0 if a.realtime else (a.speed if a.speed is not None else (1.0 if a.serve else 0.0))
    print(f"slung sitl: scenario {s.name}, controller {a.controller}, seed {a.seed}, {a.formation} formation nodes "
          f"-> {out}", file=sys.stderr)
    res = run_sitl(s, a.controller, a.seed, out, port_offset=a.port_offset, serve=a.serve, speed=speed,
                   profile=a.profile, params=_params(a), signing=a.signing == "on",
                   signing_passphrase=a.signing_passphrase, formation=a.formation,
                   output_limit_bytes=_output_limit(a))
    _write_run(res, out)
    if a.mcap:  # Foxglove (reports/mcap.py): ~0.6 ms per row, so only when asked
        write_mcap(out / "run.mcap", res.series.arrays(), s.slots_ned_m)
    ind = res.indicators
    # serve mode: the environment is the scenario's, the faults are the ground station's
    marks = tuple(m for m in scenario_marks(s) if not (a.serve and m.label.startswith("Agent")))
    write_figures({a.controller: res.series.arrays()}, s.slots_ned_m, out, s.name, marks)
    print(indicator_table(s.name, {a.controller: ind}))
    rate = (f", lockstep {ind['sim_wall_s']:.1f} s: {ind['sim_real_time_factor']:.1f}x real time"
            if ind.get("sim_real_time_factor") else "")  # the simulator's own loop
    print(f"\n{ind['t_m']:.1f} s simulated in {res.wall_s:.1f} s wall ({res.startup_s:.1f} s start-up{rate}); "
          f"outputs in {out}")
    return 0


def cmd_study(a) -> int:
    from ground_station.scenario import load_scenario
    from ground_station.inprocess.study import markdown, run_study, write
    if a.nav != "ekf" or a.swing != "estimator":
        raise ValueError(f"--nav {a.nav} --swing {a.swing}: the study flies the vehicles' own estimates only")
    s = load_scenario(a.scenario)
    out = _out_dir(a.out, f"{s.name}-study")
    print(f"slung study: {s.name}, seed {a.seed}, both controllers, every reading of SPEC-NOTES §5 -> {out}",
          file=sys.stderr)
    study = run_study(s, a.seed, _params(a), workers=a.workers,
                      progress=lambda line: print(f"  {line}", file=sys.stderr, flush=True))
    j, m = write(study, out)
    print(markdown(study))
    print(f"\noutputs in {j} and {m}")
    return 0


def cmd_model(a) -> int:
    from autopilot.formation.linear_model import model_report
    rep = model_report()
    if a.json:
        print(json.dumps(rep, indent=2))
    else:
        from ground_station.reports.tables import model_text
        print(model_text(rep))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="slung", description="Two octarotors, one slung payload: "
                                 "simulation, flight software and ground station.")
    sub = ap.add_subparsers(dest="command", required=True)

    def scenario_args(p):
        p.add_argument("--scenario", required=True, help="tc1, tc2, single (run only) or the path of a scenario file")
        p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED})")
        p.add_argument("--out", help="output folder (default: a new folder under runs/)")
        p.add_argument("--nav", choices=("ekf", "oracle"), default="ekf",
                       help="navigation source: the vehicles' EKFs (default) or the truth (oracle, for comparison)")
        p.add_argument("--swing", choices=("estimator", "oracle"), default="estimator",
                       help="swing angle source for the formation layer")
        p.add_argument("--param", action="append", metavar="NAME=VALUE",
                       help="any served parameter (repeatable), over the scenario file's 'params': "
                            "e.g. MPC_USE_HTE=0, MIS_ACC_MODE=2, MIS_TOUT_PAYLD=1, FORM_MASS_FF=1")

    p = sub.add_parser("run", help="the closed loop in one process (no sockets)")
    scenario_args(p)
    p.add_argument("--controller", choices=("baseline", "l1"), default="l1")
    # Foxglove (issue 14), as slung sitl's: a live view of the run on loopback, and the run as MCAP
    p.add_argument("--live", action="store_true",
                   help="serve a live Foxglove view (both vehicles, the payload, the cables, the reference and the "
                        "time series) on ws://127.0.0.1:PORT; the run is paced to real time (see --speed)")
    p.add_argument("--live-port", type=int, default=None, metavar="PORT",
                   help="port of the live view (default 8765, Foxglove's; 0: any free port, printed)")
    p.add_argument("--speed", type=_speed, default=None, metavar="X|max",
                   help="with --live: sim seconds per wall second (default 1: real time, as PX4 SITL; max: unpaced)")
    p.add_argument("--mcap", action="store_true",
                   help="also write OUT/run.mcap (the same scene and time series, for Foxglove)")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("compare", help="baseline and L1, and the table beside the paper's")
    scenario_args(p)
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser("sitl", help="the same scenario as separate processes over MAVLink and Zenoh")
    scenario_args(p)
    p.add_argument("--controller", choices=("baseline", "l1"), default="l1")
    p.add_argument("--serve", action="store_true", help="hold the start and wait for any ground station")
    p.add_argument("--speed", type=_speed, default=None,
                   help="sim/wall time ratio, or 'max' (= 0: as fast as possible); default: max, 1 with --serve "
                        "(real time, as PX4 SITL)")
    p.add_argument("--realtime", action="store_true", help="same as --speed 1")
    p.add_argument("--formation", choices=("separate", "composed"), default="separate",
                   help="each formation node as its own process (separate, default) or composed into its "
                        "vehicle's autopilot process (same code and messages; Zenoh still between the vehicles)")
    p.add_argument("--port-offset", type=int, default=0,
                   help=f"add this to every default port ({ports.HIL_PORT_BASE}+i, {ports.GCS_PORT}, "
                        f"{ports.VEHICLE_PORT_BASE}+i; Zenoh {ports.ZENOH_PORT_BASE} + "
                        f"{ports.ZENOH_OFFSET_STRIDE} x offset)")
    p.add_argument("--profile", action="store_true",
                   help="run every process under cProfile: OUT/profile/<process>.prof (slower)")
    p.add_argument("--signing", choices=("on", "off"), default="on",
                   help="MAVLink 2 signing of the ground-station links (default on: the key is "
                        "OUT/mavlink_signing.key, SHA-256 of the passphrase in OUT/mavlink_signing.txt; "
                        "off: unsigned, for clients without a key)")
    p.add_argument("--signing-passphrase", metavar="TEXT", default=None,
                   help="derive the signing key from this passphrase (as MAVProxy's 'signing setup' and "
                        "QGroundControl do) instead of a random one")
    # Foxglove (issue 14): a live view served by the simulator on loopback, and the run as MCAP
    p.add_argument("--live", action="store_true",
                   help="serve a live Foxglove view (both vehicles, the payload, the cables) on ws://127.0.0.1:PORT")
    p.add_argument("--live-port", type=int, default=None, metavar="PORT",
                   help="port of the live view (default 8765, Foxglove's)")
    p.add_argument("--mcap", action="store_true",
                   help="also write OUT/run.mcap (the same scene and the time series, for Foxglove)")
    p.add_argument("--max-output-mb", type=float, default=None, metavar="MB",
                   help="with --serve: size limit of the session's outputs in MB (default 300; 0: none); each "
                        "log rotates in segments within its part, the oldest deleted first (as PX4's logger "
                        "with SDLOG_DIRS_MAX), every deletion in events.txt and indicators.json")
    p.set_defaults(func=cmd_sitl)
    p = sub.add_parser("world", help="the simulator's world file of a scenario (for a simulator started by "
                                     "hand or in a container)")
    p.add_argument("--scenario", required=True, help="tc1, tc2 or the path of a scenario file")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"random seed (default {DEFAULT_SEED})")
    p.add_argument("--out", required=True, help="the world file to write (JSON)")
    p.add_argument("--host", default=ports.HOST, help=f"address the simulator listens on (default {ports.HOST})")
    p.add_argument("--speed", type=float, default=1.0, help="sim/wall time ratio (default 1: real time; 0: max)")
    p.add_argument("--until-signal", action="store_true", help="run until stopped, not the scenario's duration")
    p.add_argument("--port-offset", type=int, default=0, help="add this to the HIL ports 4560+i")
    p.set_defaults(func=cmd_world)
    p = sub.add_parser("study", help="every documented reading of the paper with both controllers, beside "
                                     "the paper's table (SPEC-NOTES §5)")
    scenario_args(p)
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: the machine's cores)")
    p.set_defaults(func=cmd_study)
    p = sub.add_parser("model", help="trim, linear model blocks, eigenvalues and constants")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_model)
    from ground_station.campaign.cli import add_parser as add_campaign_parser
    add_campaign_parser(sub)
    from ground_station.client.gcs_cli import add_gcs_parser
    add_gcs_parser(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, RuntimeError, OSError) as e:
        print(f"slung {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what was finished is stored (campaign rows, run outputs)
        print(f"slung {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
