"""Soak and flood a live SITL (issue 12): hostile input on every port it opens, bounded in
count and time, and the figures a reviewer asks for.

    python benchmarks/soak.py [--frames 150000] [--seconds 120] [--session-minutes 0]
                              [--session-sim-minutes 0] [--port-offset N]

Starts ``slung sitl --scenario tc1 --serve --speed 0`` on loopback, then
1. measures the lockstep factor (simulated / wall time, from vehicle 1's ATTITUDE
   ``time_boot_ms``) and every child's resident memory;
2. floods, in turn: each autopilot's MAVLink port with random bytes, well-formed frames of
   random messages with random field values, and 64 KB datagrams of PARAM_REQUEST_LIST (the
   PARAM_VALUEs that come back are counted: the amplification); each simulator HIL port with
   extra connections and garbage (a second client must be refused); the run's Zenoh peers with
   a stranger's session putting random payloads on every topic; the lockstep factor is
   measured during each flood;
3. measures memory again, optionally keeps the session running ``--session-minutes``,
   or until vehicle 1's simulated clock reaches ``--session-sim-minutes``, stops it with SIGINT
   and checks that every output is complete: the files exist, truth.csv (its segments kept
   under the session's size limit, ``--max-output-mb``) has the rows the simulator's summary
   says it wrote less those the limit deleted, the indicators' window, the folder's size, and
   how long each child and the launcher took to end.
Prints one table: frames sent per port, children alive, lockstep factor before / under each
flood / after, memory before and after, the stop's exit code and the outputs found.
Loopback only; every flood stops after ``--frames`` frames or ``--seconds`` seconds.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from contract.ports import HOST, N_VEHICLES, PROCESS_NAMES, Ports  # noqa: E402
from autopilot.protocols.messages import key  # noqa: E402

OUTPUTS = ("indicators.json", "timeseries.csv", "events.txt", "sim/truth.csv", "sim/simulator_summary.json")


def rss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


class Listener:
    """The ground-station end: UDP on the run's GCS port, counting what the vehicles send."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:{HOST}:{port}", source_system=255, source_component=190,
                                               dialect="common")
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)

    def lockstep_factor(self, seconds: float) -> float:
        """Simulated seconds per wall second over ``seconds``, from vehicle 1's ATTITUDE stamps."""
        first = last = None
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
            if m is None or m.get_srcSystem() != 1:
                continue
            sample = (time.monotonic(), m.time_boot_ms * 1e-3)
            first = first or sample
            last = sample
        if first is None or last is first or last[0] <= first[0]:
            return 0.0
        return (last[1] - first[1]) / (last[0] - first[0])

    def sim_time_s(self, timeout_s: float = 5.0) -> float:
        """Vehicle 1's simulated time [s]: the stamp of the newest ATTITUDE after draining every
        queued datagram (reading one message per call fell minutes behind the vehicles); -1 if
        none came within ``timeout_s``."""
        latest, deadline = -1.0, time.monotonic() + timeout_s
        while True:
            m = self.conn.recv_match(type="ATTITUDE", blocking=latest < 0, timeout=0.2)
            if m is None:
                if latest >= 0 or time.monotonic() > deadline:
                    return latest
                continue
            if m.get_srcSystem() == 1:
                latest = max(latest, m.time_boot_ms * 1e-3)

    def count(self, msg_type: str, seconds: float) -> int:
        n, deadline = 0, time.monotonic() + seconds
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            n += m is not None and m.get_type() == msg_type
        return n


def random_frame(rng: random.Random, mv) -> bytes:
    """A well-formed MAVLink 2 frame of a random common message with random field values."""
    ids = list(mav.mavlink_map)
    cls = mav.mavlink_map[rng.choice(ids)]
    args = []
    for ftype, flen in zip(cls.fieldtypes, cls.array_lengths):
        if ftype == "char":
            args.append(bytes(rng.randrange(32, 127) for _ in range(max(flen, 1))))
            continue
        def one():
            if ftype in ("float", "double"):
                return rng.choice([float("nan"), float("inf"), -1e30, 0.0, rng.uniform(-1e6, 1e6)])
            bits = int("".join(c for c in ftype if c.isdigit()) or 8)
            lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if ftype.startswith("int") else (0, (1 << bits) - 1)
            return rng.randint(lo, hi)
        args.append([one() for _ in range(flen)] if flen else one())
    try:
        return cls(*args).pack(mv)
    except Exception:  # a field pymavlink itself refuses to pack: send random bytes instead
        return bytes(rng.randrange(256) for _ in range(rng.randrange(12, 280)))


def flood_udp(port: int, frames: int, seconds: float, rng: random.Random) -> int:
    mv = mav.MAVLink(None, srcSystem=rng.randrange(1, 255), srcComponent=rng.randrange(1, 255))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent, deadline = 0, time.monotonic() + seconds
    while sent < frames and time.monotonic() < deadline:
        kind = sent % 3
        data = (bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))) if kind == 0
                else random_frame(rng, mv) if kind == 1
                else bytes([0xFD]) + bytes(rng.randrange(256) for _ in range(rng.randrange(9, 280))))
        try:
            s.sendto(data, (HOST, port))
        except OSError:
            pass
        sent += 1
    s.close()
    return sent


def param_list_bomb(port: int, listener: Listener, datagrams: int) -> tuple[int, int]:
    """64 KB datagrams of PARAM_REQUEST_LIST frames from the ground-station socket itself (so
    the answers come back to it); returns (requests sent, PARAM_VALUE received within 5 s)."""
    mv = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    one = mav.MAVLink_param_request_list_message(1, 1).pack(mv)
    per = 65000 // len(one)
    for _ in range(datagrams):
        listener.conn.port.sendto(one * per, (HOST, port))
    return datagrams * per, listener.count("PARAM_VALUE", 5.0)


def flood_hil(port: int, connections: int, rng: random.Random) -> tuple[int, int]:
    """Extra TCP clients on a served HIL port; returns (attempts, connections the server kept
    open for more than 1 s: a second client must not be served)."""
    kept = 0
    for _ in range(connections):
        try:
            c = socket.create_connection((HOST, port), timeout=1.0)
        except OSError:
            continue
        try:
            c.sendall(bytes(rng.randrange(256) for _ in range(512)))
            c.settimeout(1.0)
            try:
                kept += c.recv(1) != b""  # data or still open after 1 s: served
            except socket.timeout:
                kept += 1
            except OSError:
                pass
        finally:
            c.close()
    return connections, kept


def flood_zenoh(base_port: int, frames: int, seconds: float, rng: random.Random) -> tuple[int, int]:
    """A stranger's Zenoh peer (no credentials) joins the run's peers, listens 2 s for the
    run's keys (the namespace is random per run) and puts random payloads on them and on every
    topic of that namespace. Returns (samples it saw, puts it made)."""
    import zenoh
    cfg = {"mode": "peer", "connect": {"endpoints": [f"tcp/{HOST}:{base_port + j}" for j in range(5)]},
           "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    s = zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
    seen = []
    sub = s.declare_subscriber("slung/**", lambda sample: seen.append(str(sample.key_expr)))
    time.sleep(2.0)
    sub.undeclare()
    namespace = seen[0].split("/")[2] if seen else "default"
    keys = [key(namespace, t, a) for t, a in (("estimate", 1), ("estimate", 2), ("reference", None),
                                              ("setpoint", 1), ("setpoint", 2), ("l1_share", 2))]
    sent, deadline = 0, time.monotonic() + seconds
    while sent < frames and time.monotonic() < deadline:
        s.put(rng.choice(keys), bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200))))
        sent += 1
    s.close()
    return len(seen), sent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=150_000, help="frames per flood (default 150000)")
    ap.add_argument("--seconds", type=float, default=120.0, help="time bound of each flood [s]")
    ap.add_argument("--session-minutes", type=float, default=0.0, help="keep the session this long before the stop")
    ap.add_argument("--session-sim-minutes", type=float, default=0.0,
                    help="keep the session until this much simulated time has flown (accelerated), then stop")
    ap.add_argument("--max-output-mb", type=float, default=None,
                    help="the session's size limit (slung sitl --max-output-mb; default: the launcher's, 300 MB)")
    ap.add_argument("--port-offset", type=int, default=37)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    ports = Ports(a.port_offset)
    out = Path(a.out or f"/tmp/soak-{os.getpid()}")
    launcher = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "sitl", "--scenario", "tc1", "--serve",
                                 "--speed", "0", "--port-offset", str(a.port_offset), "--out", str(out)]
                                + ([] if a.max_output_mb is None else ["--max-output-mb", f"{a.max_output_mb:g}"]),
                                cwd=ROOT, stderr=subprocess.PIPE, text=True, start_new_session=True)
    rows = []
    try:
        t0 = time.monotonic()
        for line in launcher.stderr:
            if "serving:" in line:
                break
            if time.monotonic() - t0 > 180:
                raise SystemExit("soak: the SITL did not come up within 180 s")
        pids = json.loads((out / "pids.json").read_text())
        pids = {k: v for k, v in pids.items() if k in PROCESS_NAMES}
        listener = Listener(ports.gcs)
        mem0 = {k: rss_kib(p) for k, p in pids.items()}
        rows.append(("lockstep factor, quiet", f"{listener.lockstep_factor(5.0):.2f}x"))
        for i in range(N_VEHICLES):
            res = {}
            th = threading.Thread(target=lambda: res.setdefault("n", flood_udp(ports.local(i), a.frames, a.seconds, rng)))
            th.start()
            factor = listener.lockstep_factor(min(5.0, a.seconds))
            th.join()
            rows.append((f"udp {ports.local(i)} (autopilot {i + 1}): frames sent", res["n"]))
            rows.append(("lockstep factor under that flood", f"{factor:.2f}x"))
        sent, seen = param_list_bomb(ports.local(0), listener, 4)
        rows.append(("PARAM_REQUEST_LIST frames sent (4 x 64 KB)", sent))
        rows.append(("PARAM_VALUE received for them (5 s)", seen))
        for i in range(N_VEHICLES):
            tried, kept = flood_hil(ports.sim(i), 20, rng)
            rows.append((f"tcp {ports.sim(i)} (HIL {i + 1}): extra clients / served", f"{tried} / {kept}"))
        seen, n = flood_zenoh(ports.zenoh, min(a.frames, 20_000), a.seconds, rng)
        rows.append(("zenoh stranger: samples it saw in 2 s / puts it made", f"{seen} / {n}"))
        rows.append(("lockstep factor, after", f"{listener.lockstep_factor(5.0):.2f}x"))
        if a.session_minutes > 0:
            time.sleep(60.0 * a.session_minutes)
        if a.session_sim_minutes > 0:
            t_wall = time.monotonic()
            while listener.sim_time_s() < 60.0 * a.session_sim_minutes and launcher.poll() is None:
                time.sleep(1.0)
            rows.append(("session: simulated at the stop / wall of the session",
                         f"{listener.sim_time_s():.0f} s / {time.monotonic() - t_wall:.0f} s"))
        dead = [k for k, p in pids.items() if not alive(p)]
        rows.append(("children alive", f"{len(pids) - len(dead)} / {len(pids)}" + (f" (dead: {dead})" if dead else "")))
        for k, p in pids.items():
            rows.append((f"RSS {k} before / after [MiB]", f"{mem0[k] / 1024:.0f} / {rss_kib(p) / 1024:.0f}"))
        listener.conn.close()
        t_stop = time.monotonic()
        if launcher.poll() is not None:
            raise SystemExit(f"soak: the launcher ended by itself (exit {launcher.returncode}) before the stop")
        os.killpg(launcher.pid, signal.SIGINT)
        children_gone = None
        while launcher.poll() is None and time.monotonic() - t_stop < 600:
            if children_gone is None and not any(alive(p) for p in pids.values()):
                children_gone = time.monotonic() - t_stop
            time.sleep(0.02)
        rc = launcher.wait(timeout=5)
        if children_gone is None:
            children_gone = time.monotonic() - t_stop
        rows.append(("stop: every child gone after SIGINT", f"{children_gone:.2f} s"))
        rows.append(("stop: launcher exit code, seconds (incl. indicators and figures)",
                     f"{rc}, {time.monotonic() - t_stop:.1f} s"))
        missing = [f for f in OUTPUTS if not (out / f).is_file()]
        rows.append(("outputs present", "yes" if not missing else f"missing {missing}"))
        if (out / "sim/simulator_summary.json").is_file() and (out / "sim/truth.csv").is_file():
            from contract.output_budget import kept_files
            summary = json.loads((out / "sim/simulator_summary.json").read_text())
            rows_on_disk = 0
            for seg in kept_files(out / "sim/truth.csv"):  # the segments the size limit kept
                with open(seg, "rb") as f:
                    rows_on_disk += sum(1 for _ in f) - 1  # one header line of column names
            deleted = summary.get("truth_rows_deleted", 0)
            rows.append(("truth.csv rows on disk / in the summary - deleted by the limit",
                         f"{rows_on_disk} / {summary.get('truth_rows')} - {deleted} "
                         f"(incomplete: {summary.get('outputs_incomplete')})"))
        if (out / "indicators.json").is_file():
            ind = json.loads((out / "indicators.json").read_text())
            w = ind.get("window_s")
            rows.append(("indicators' window [s] (size limit [MB])",
                         f"{w[0]:.1f}-{w[1]:.1f} ({(ind.get('output_limit_bytes') or 0) / 1e6:g})" if w else "none"))
        sizes = {str(pth.relative_to(out)): pth.stat().st_size for pth in out.rglob("*") if pth.is_file()}
        rows.append(("output size [MB] (largest file)", f"{sum(sizes.values()) / 1e6:.0f} "
                     f"({max(sizes, key=sizes.get)} {max(sizes.values()) / 1e6:.0f})"))
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
    width = max(len(r[0]) for r in rows)
    print(f"soak of slung sitl --serve (tc1, offset {a.port_offset}, seed {a.seed}); outputs in {out}")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
