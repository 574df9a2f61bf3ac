"""``slung gcs ...``: the ground station's subcommands (shared/CLI.md "Ground station").

Each ``cmd_*(args) -> int`` returns 0 on success; on failure it prints one line
``slung gcs <verb>: <reason>`` to stderr and returns 1 (e.g. "vehicle 2: no heartbeat within
5 s", "upload rejected: MAV_MISSION_UNSUPPORTED at item 3"). ``add_gcs_parser(subparsers)``
hooks them into the ``slung`` parser (``args.func(args)``); ``python -m ground_station.client.gcs_cli``
runs them stand-alone.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from contract.ports import GCS_PORT
from contract.signing import SigningKeyError, read_key_file, write_key_file
from ground_station.client.mavlink_client import GcsError, GroundStation
from ground_station.missions.mission_io import (MAV_CMD_NAV_WAYPOINT, GLOBAL_FRAMES, Mission, MissionFileError,
                                       read_mission, render_wpl, write_mission)

VEHICLES = (1, 2)  # sysids of Agent 1 and Agent 2 (sitl.md)
HEARTBEAT_WAIT_S = 5.0  # s to wait for a vehicle's first heartbeat


def _targets(arg) -> list[int]:
    if arg in (None, "all"):
        return list(VEHICLES)
    try:
        n = int(arg)
    except ValueError:
        raise ValueError(f"--vehicle {arg!r}: allowed 1, 2 or all") from None
    if n not in VEHICLES:
        raise ValueError(f"--vehicle {n}: allowed 1, 2 or all")
    return [n]


def _station(a) -> GroundStation:
    key = read_key_file(a.signing_key) if getattr(a, "signing_key", None) else None
    return GroundStation(port=a.gcs_port, host=a.gcs_host, signing_key=key)


def keygen(a) -> int:
    """Write a new 32-byte MAVLink signing key to FILE (64 hex characters, mode 0600)."""
    write_key_file(a.file, overwrite=a.force)
    print(f"signing key written to {a.file} (64 hex characters, mode 0600): pass it as --signing-key {a.file} "
          "to the autopilots and the ground station")
    return 0


def _run(verb, fn, a) -> int:
    try:
        return fn(a)
    except (GcsError, MissionFileError, SigningKeyError, ValueError, OSError) as e:
        print(f"slung gcs {verb}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def _home():
    from ground_station.missions.mission_build import default_home
    return default_home()


def upload(a) -> int:
    mission = read_mission(a.file)
    targets = _targets(a.vehicle)
    with _station(a) as gs:
        gs.wait_heartbeat(targets, a.timeout)
        for v in targets:
            ack = gs.upload_mission(v, mission.items)
            if not ack.ok:
                where = f" at item {ack.item}" if ack.item is not None else ""
                raise GcsError(f"vehicle {v}: upload rejected: {ack.name}{where}")
            print(f"vehicle {v}: {len(mission.items)} items uploaded ({ack.name})")
    return 0


def download(a) -> int:
    v = _targets(a.vehicle)[0] if a.vehicle != "all" else 1
    with _station(a) as gs:
        gs.wait_heartbeat([v], a.timeout)
        items = gs.download_mission(v)
    mission = Mission(_home(), items)
    if a.out:
        write_mission(a.out, mission)
        print(f"vehicle {v}: {len(items)} items -> {a.out}")
    else:
        sys.stdout.write(render_wpl(mission))
    return 0


def _each(a, action, label) -> int:
    targets = _targets(a.vehicle)
    with _station(a) as gs:
        gs.wait_heartbeat(targets, a.timeout)
        for v in targets:
            action(gs, v)
            print(f"vehicle {v}: {label} accepted")
    return 0


def start(a) -> int:
    return _each(a, lambda gs, v: gs.mission_start(v), "MAV_CMD_MISSION_START")


def arm(a) -> int:
    return _each(a, lambda gs, v: gs.arm(v), "arm")


def disarm(a) -> int:
    return _each(a, lambda gs, v: gs.disarm(v, force=a.force), "disarm")


def _type_name(param_type: int) -> str:
    return {6: "INT32", 9: "REAL32"}.get(param_type, str(param_type))  # MAV_PARAM_TYPE


def _value_text(value: float, param_type: int) -> str:
    return f"{int(value)}" if param_type == 6 else f"{value:.7g}"


def param(a) -> int:
    """``param get NAME`` / ``param set NAME VALUE`` / ``param list [PREFIX]`` on each vehicle."""
    if a.action in ("get", "set") and not a.name:
        raise ValueError(f"param {a.action}: NAME is required")
    if a.action == "set" and a.value is None:
        raise ValueError("param set: VALUE is required (a number)")
    if a.action == "list" and a.value is not None:
        raise ValueError("param list: takes at most a name prefix")
    targets = _targets(a.vehicle)
    with _station(a) as gs:
        gs.wait_heartbeat(targets, a.timeout)
        for v in targets:
            if a.action == "get":
                value, ptype = gs.param_read(v, a.name)
                print(f"vehicle {v}: {a.name} = {_value_text(value, ptype)} ({_type_name(ptype)})")
            elif a.action == "set":
                _, ptype = gs.param_read(v, a.name)
                got = gs.param_set(v, a.name, a.value, ptype)
                sent = float(round(a.value)) if ptype == 6 else float(np.float32(a.value))  # what the wire holds
                if got != sent:  # PX4's refusal: the old value echoed, the reason in a STATUSTEXT
                    raise GcsError(f"vehicle {v}: {a.name} refused, still {_value_text(got, ptype)} "
                                   f"({gs.vehicles[v].statustext[-1][1] if gs.vehicles[v].statustext else 'no reason'})")
                print(f"vehicle {v}: {a.name} = {_value_text(got, ptype)} ({_type_name(ptype)})")
            else:
                values = gs.param_list(v)
                for name in sorted(values):
                    if a.name is None or name.startswith(a.name):
                        value, ptype = values[name]
                        print(f"vehicle {v}: {name} = {_value_text(value, ptype)} ({_type_name(ptype)})")
    return 0


def inject_failure(a) -> int:
    with _station(a) as gs:
        gs.wait_heartbeat([a.vehicle], a.timeout)
        gs.inject_failure(a.vehicle, a.motor, a.loss, a.at)
    when = "now" if a.at == 0 else f"at t = {a.at:g} s"
    print(f"vehicle {a.vehicle}: motor {a.motor} loses {a.loss:.0%} speed {when} (accepted)")
    return 0


def _address(text: str) -> tuple:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--announce {text!r}: expected HOST:PORT (e.g. autopilot1:18570)")
    return host, int(port)


def fly(a) -> int:
    """Upload the scenario's mission to both vehicles, schedule its faults, arm and start them
    (what ``slung sitl`` does as its ground station), then exit."""
    from ground_station.client.fly import start_scenario
    from ground_station.scenario import load_scenario
    s = load_scenario(a.scenario)
    addresses = [_address(x) for x in a.announce or []]
    with _station(a) as gs:
        for addr in addresses:  # vehicles that send their telemetry elsewhere learn this station
            gs.announce(addr)
        deadline = time.monotonic() + a.timeout
        while True:
            try:
                gs.wait_heartbeat(list(VEHICLES), min(1.0, max(0.1, deadline - time.monotonic())))
                break
            except GcsError:
                if time.monotonic() >= deadline:
                    raise
                for addr in addresses:
                    gs.announce(addr)
        faults = start_scenario(gs, s, _home())
    print(f"scenario {s.name}: mission uploaded to both vehicles, {len(faults)} fault(s) scheduled, armed, started")
    return 0


# --- status ---------------------------------------------------------------------------------------
def _formation_context(a):
    """(gamma_bar (3,), [(seq, ned)] of the mission's waypoints) for the status display."""
    from ground_station.missions.mission_build import build_mission, item_position_to_ned
    from ground_station.scenario import load_scenario
    s = load_scenario(a.scenario)
    mission = read_mission(a.mission) if a.mission else build_mission(s)
    wps = [(it.seq, item_position_to_ned(it, mission.home)) for it in mission.items
           if it.command == MAV_CMD_NAV_WAYPOINT and it.frame in GLOBAL_FRAMES]
    return s.separation_ned_m, wps


def format_status(status: dict, gamma, waypoints, now: float | None = None) -> str:
    """Text of one formation snapshot: per vehicle link, mode, mission progress, position, attitude;
    then the formation: separation error (r_1 - r_2) - gamma_bar, centre to the current waypoint,
    swing angle (if a vehicle sends it)."""
    now = time.monotonic() if now is None else now
    lines = []
    for sysid in VEHICLES:
        v = status.get(sysid)
        if v is None:
            lines.append(f"vehicle {sysid}: no heartbeat")
            continue
        age = v.heartbeat_age(now)
        link = f"link {'OK' if age < 3.0 else 'LOST'} (heartbeat {age:.1f} s ago)"
        prog = "mission -" if v.mission_current is None else \
            f"mission item {v.mission_current}" + (f"/{v.mission_total}" if v.mission_total else "") + \
            (f", reached {v.last_reached}" if v.last_reached is not None else "")
        pos = "position -" if v.position_ned is None else \
            "NED [{:8.2f} {:8.2f} {:8.2f}] m".format(*v.position_ned)
        att = "" if v.attitude_rpy is None else \
            " rpy [{:6.1f} {:6.1f} {:6.1f}] deg".format(*(math.degrees(x) for x in v.attitude_rpy))
        lines.append(f"vehicle {sysid}: {link}, {'ARMED' if v.armed else 'disarmed'}, {prog}, {pos}{att}")
        if v.statustext:
            sev, text = v.statustext[-1]
            lines.append(f"    last STATUSTEXT (severity {sev}): {text}")
    v1, v2 = status.get(1), status.get(2)
    if v1 and v2 and v1.position_ned and v2.position_ned:
        err = [a - b - g for a, b, g in zip(v1.position_ned, v2.position_ned, gamma)]
        centre = [(a + b) / 2 for a, b in zip(v1.position_ned, v2.position_ned)]
        txt = "formation: separation error {:.2f} m [{:.2f} {:.2f} {:.2f}]".format(math.hypot(*err), *err)
        cur = v1.mission_current
        target = next((ned for seq, ned in waypoints if cur is not None and seq >= cur), None)
        if target is not None:
            txt += f", centre to current waypoint {math.dist(centre, target):.2f} m"
        swing = v1.swing_angle if v1.swing_angle is not None else v2.swing_angle
        txt += ", swing -" if swing is None else f", swing {math.degrees(swing):.2f} deg"
        lines.append(txt)
    else:
        lines.append("formation: waiting for both vehicles' LOCAL_POSITION_NED")
    return "\n".join(lines)


def status(a) -> int:
    gamma, wps = _formation_context(a)
    with _station(a) as gs:
        deadline = time.monotonic() + a.timeout
        while not all(s in gs.vehicles for s in VEHICLES) and time.monotonic() < deadline:
            gs.poll(0.05)
        if not gs.vehicles:
            raise GcsError(f"no heartbeat from any vehicle within {a.timeout:g} s (UDP {a.gcs_host}:{gs.port})")
        end = time.monotonic() + a.listen
        while time.monotonic() < end:  # collect a full round of telemetry
            gs.poll(0.05)
        if a.once:
            print(format_status(gs.status(), gamma, wps))
            return 0
        while True:
            print(format_status(gs.status(), gamma, wps), end="\n\n", flush=True)
            end = time.monotonic() + a.period
            while time.monotonic() < end:
                gs.poll(0.05)


# --- parser ---------------------------------------------------------------------------------------
def add_gcs_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``gcs`` with its subcommands to an argparse ``subparsers``; each sets ``func``."""
    gp = subparsers.add_parser("gcs", help="ground station: missions, commands, failure injection, status")
    sub = gp.add_subparsers(dest="gcs_command", required=True)

    def common(p, vehicle=True, default="all"):
        p.add_argument("--gcs-port", type=int, default=GCS_PORT, help=f"UDP port to listen on (default {GCS_PORT})")
        p.add_argument("--gcs-host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
        p.add_argument("--timeout", type=float, default=HEARTBEAT_WAIT_S,
                       help=f"seconds to wait for the vehicles' heartbeats (default {HEARTBEAT_WAIT_S:g})")
        p.add_argument("--signing-key", metavar="FILE", default=None,
                       help="MAVLink 2 signing key file (64 hex characters; 'slung gcs keygen FILE'): sign what is "
                            "sent, take only signed frames (default: signing off)")
        if vehicle:
            p.add_argument("--vehicle", default=default, help=f"1, 2 or all (default {default})")

    def add(name, fn, help_, **kw):
        p = sub.add_parser(name, help=help_)
        common(p, **kw)
        p.set_defaults(func=lambda a, fn=fn, name=name: _run(name, fn, a))
        return p

    p = sub.add_parser("keygen", help="write a new MAVLink 2 signing key file (for --signing-key)")
    p.add_argument("file", help="key file to create (refused if it exists, unless --force)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    p.set_defaults(func=lambda a: _run("keygen", keygen, a))
    p = add("upload", upload, "upload a .plan or QGC WPL 110 mission (mission protocol)")
    p.add_argument("file", help="mission file (.plan or QGC WPL 110)")
    p = add("download", download, "read a vehicle's mission back", default="1")
    p.add_argument("--out", help="write to FILE (.plan or .waypoints) instead of printing QGC WPL to stdout")
    add("start", start, "MAV_CMD_MISSION_START")
    add("arm", arm, "arm (MAV_CMD_COMPONENT_ARM_DISARM)")
    p = add("disarm", disarm, "disarm (MAV_CMD_COMPONENT_ARM_DISARM)")
    p.add_argument("--force", action="store_true", help="force disarm (param2 = 21196)")
    p = add("inject-failure", inject_failure, "MAV_CMD_INJECT_FAILURE: a rotor turns slower", vehicle=False)
    p.add_argument("--vehicle", type=int, required=True, choices=VEHICLES, help="1 or 2")
    p.add_argument("--motor", type=int, required=True, choices=range(0, 9), metavar="K", help="motor 1..8 (0 = all)")
    p.add_argument("--loss", type=float, required=True, help="speed-loss fraction in [0, 1]")
    p.add_argument("--at", type=float, default=0.0, help="activation time [s simulated time] (default 0 = now)")
    p = add("fly", fly, "upload a scenario's mission to both vehicles, schedule its faults, arm and start "
                        "(slung sitl's ground-station sequence), then exit", vehicle=False)
    p.add_argument("--scenario", required=True, help="tc1, tc2 or the path of a scenario file")
    p.add_argument("--announce", action="append", metavar="HOST:PORT",
                   help="send a heartbeat to this vehicle address first (repeatable): vehicles that send their "
                        "telemetry to another ground station then answer this one too")
    p = add("param", param, "the parameter protocol: param get NAME | set NAME VALUE | list [PREFIX]")
    p.add_argument("action", choices=("get", "set", "list"))
    p.add_argument("name", nargs="?", default=None, help="parameter name (list: a prefix, e.g. MC_)")
    p.add_argument("value", nargs="?", type=float, default=None, help="set: the new value")
    p = add("status", status, "live formation status (positions, errors, swing, mission, links)", vehicle=False)
    p.add_argument("--once", action="store_true", help="print one snapshot and exit")
    p.add_argument("--scenario", default="tc1", help="scenario for gamma_bar and waypoints (default tc1)")
    p.add_argument("--mission", help="mission file for the waypoints (default: built from the scenario)")
    p.add_argument("--listen", type=float, default=1.5, help="seconds of telemetry per snapshot (default 1.5)")
    p.add_argument("--period", type=float, default=1.0, help="seconds between live snapshots (default 1)")
    return gp


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="slung")
    add_gcs_parser(ap.add_subparsers(dest="command", required=True))
    a = ap.parse_args(argv)
    return a.func(a)


if __name__ == "__main__":
    sys.exit(main())
