"""docker/compose.yaml: its services and commands match the command line of each process.

No Docker engine runs on these machines, so the test parses the compose file and hands every
service's command to the argparse parser of the module it starts: a renamed or removed option
fails here, not in a user's container."""
import importlib
import json
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit
COMPOSE = Path(__file__).resolve().parents[2] / "docker" / "compose.yaml"
EXPECTED = {"zenoh", "world", "simulator", "autopilot1", "autopilot2", "formation1", "formation2", "gcs"}
ROOT = COMPOSE.parents[1]


def _services():
    text = COMPOSE.read_text()
    body = text.split("\nservices:\n", 1)[1]
    services, name = {}, None
    for line in body.splitlines():
        m = re.match(r"^  ([a-z0-9_]+):\s*$", line)
        if m:
            name = m.group(1)
            services[name] = None
        m = re.match(r"^    command: (\[.*\])\s*$", line)
        if m and name:
            services[name] = json.loads(m.group(1))
    return services


def _expand(arg: str) -> str:
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", arg)  # compose's ${VAR:-default}


def test_services_are_the_sitl_processes():
    assert set(_services()) == EXPECTED  # the five SITL processes, the router, the world file and a GCS


@pytest.mark.parametrize("service", sorted(EXPECTED - {"zenoh"}))
def test_commands_parse_with_the_real_parsers(service):
    cmd = [_expand(a) for a in _services()[service]]
    if cmd[0] == "slung":
        from ground_station.cli import build_parser
        args = build_parser().parse_args(cmd[1:])
        if service == "world":  # the simulator's world file from the scenario, listening beyond loopback
            assert args.command == "world" and args.out == "/world/world.json" and args.host == "0.0.0.0"
        else:  # the one-shot ground station: upload, faults, arm, start, and the vehicles learn it
            assert (args.command, args.gcs_command) == ("gcs", "fly")
            assert args.announce == ["autopilot1:18570", "autopilot2:18571"] and args.gcs_host == "0.0.0.0"
        return
    assert cmd[:2] == ["python", "-m"]
    module = importlib.import_module(cmd[2])
    args = module.build_parser().parse_args(cmd[3:])
    # containers cannot share loopback: every service must bind or connect beyond it
    if cmd[2] == "autopilot.processes.autopilot_node":
        assert args.hil_host == "simulator" and args.host == "0.0.0.0" and args.zenoh_router == "tcp/zenoh:7447"
        assert args.gcs_host == "host.docker.internal"  # telemetry to the host's 14550 (a host QGC)
    if cmd[2] == "autopilot.processes.formation_node":
        assert args.zenoh_router == "tcp/zenoh:7447"
    if cmd[2] == "ground_station.sitl.zenoh_router":  # the project's own router: versions equal
        assert args.listen == ["tcp/0.0.0.0:7447"]
    if cmd[2] == "simulator.process.hil_server":
        assert args.host == "0.0.0.0"


def test_the_host_keeps_its_ports_and_reaches_the_vehicles():
    """No port mapping (a ground station on the host keeps UDP 14550); the autopilots resolve
    host.docker.internal to the host; the simulator starts after the world file is written."""
    text = COMPOSE.read_text()
    assert "ports:" not in text and "14550:14550" not in text
    assert text.count('extra_hosts: ["host.docker.internal:host-gateway"]') == 2
    assert "world: {condition: service_completed_successfully}" in text
    assert "eclipse/zenoh" not in text  # no separately versioned router image


def test_image_ships_the_data_warms_numba_and_ignores_the_rest():
    docker = (ROOT / "docker" / "Dockerfile").read_text()
    assert "COPY mission_files ./mission_files" in docker and "pip install --no-cache-dir ." in docker
    assert "warm_up_cores()" in docker  # compiled at build: no container compiles at start
    ignore = (ROOT / ".dockerignore").read_text().split()
    assert {".git", ".venv", "runs", "tests"} <= set(ignore)


def test_every_process_writes_under_the_served_size_limit():
    """A containerised session runs as long as the user keeps it up: every process gets the
    launcher's served default size limit (contract/output_budget.py LIMIT_ENV, DEFAULT_LIMIT_MB),
    which limit_from_env reads back as that many bytes."""
    from contract.output_budget import DEFAULT_LIMIT_MB, LIMIT_ENV, limit_from_env
    text = COMPOSE.read_text()
    env = text.split("x-env: &env\n", 1)[1].split("\nservices:\n", 1)[0]
    m = re.search(rf"^  {LIMIT_ENV}: (.+)$", env, re.M)
    assert m, env
    value = _expand(m.group(1).strip())
    assert limit_from_env({LIMIT_ENV: value}) == round(DEFAULT_LIMIT_MB * 1e6)
    # every process service (not the router, the world file or the one-shot GCS) takes that environment
    for name in ("simulator", "autopilot1", "autopilot2", "formation1", "formation2"):
        block = re.search(rf"\n  {name}:\n((?:    .*\n)+)", text).group(1)
        assert "environment: *env" in block, name
