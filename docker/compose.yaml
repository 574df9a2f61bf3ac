# Each SITL process in its own container, wired by MAVLink and Zenoh addresses; the image is
# docker/Dockerfile. Zenoh runs through a router here (containers do not share loopback; the
# router is the project's own, so its version equals the clients'); on one machine `slung sitl`
# needs no router. The `world` service writes the simulator's world file from the scenario,
# the `gcs` service uploads the mission to both vehicles, schedules the faults, arms and starts
# them, then exits. The vehicles send their telemetry to the host's UDP 14550
# (host.docker.internal), where a ground station on the host (QGroundControl, MAVProxy,
# `slung gcs status`) sees them; nothing of it is published on the host's ports.
# Inside the compose network MAVLink signing, the HIL token and Zenoh authentication are off
# (ARCHITECTURE.md, Trust: `slung sitl` turns them on for its own runs).
#   docker compose -f docker/compose.yaml up
#   SCENARIO=tc2 START_D=-50 CONTROLLER=baseline docker compose -f docker/compose.yaml up
# (START_D: the scenario's start height, NED down [m]: tc1 -20, tc2 -50; OUTPUT_LIMIT_BYTES: the
# outputs' size limit, default 300 MB, 0 = none)
x-image: &image
  build: {context: .., dockerfile: docker/Dockerfile}
  image: slung-sitl:latest
x-env: &env
  NAMESPACE: ${NAMESPACE:-default}
  # the outputs' size limit of every process [bytes] (contract/output_budget.py: rotated
  # segments, the oldest deleted and reported), as `slung sitl --serve`'s default 300 MB; 0: none
  SLUNG_OUTPUT_LIMIT_BYTES: ${OUTPUT_LIMIT_BYTES:-300000000}
services:
  zenoh:
    <<: *image
    command: ["python", "-m", "ground_station.sitl.zenoh_router", "--listen", "tcp/0.0.0.0:7447"]
  world:
    <<: *image
    volumes: ["world:/world"]
    command: ["slung", "world", "--scenario", "${SCENARIO:-tc1}", "--out", "/world/world.json", "--host", "0.0.0.0", "--speed", "${SPEED:-1}"]
  simulator:
    <<: *image
    environment: *env
    volumes: ["world:/world"]
    depends_on:
      world: {condition: service_completed_successfully}
    command: ["python", "-m", "simulator.process.hil_server", "--config", "/world/world.json", "--out", "/world/sim", "--host", "0.0.0.0"]
  autopilot1:
    <<: *image
    environment: *env
    extra_hosts: ["host.docker.internal:host-gateway"]
    depends_on: [simulator, zenoh]
    command: ["python", "-m", "autopilot.processes.autopilot_node", "--instance", "0", "--hil-host", "simulator", "--host", "0.0.0.0", "--gcs-host", "${GCS_HOST:-host.docker.internal}", "--start-reference", "0", "0", "${START_D:--20}", "--namespace", "${NAMESPACE:-default}", "--zenoh-router", "tcp/zenoh:7447"]
  autopilot2:
    <<: *image
    environment: *env
    extra_hosts: ["host.docker.internal:host-gateway"]
    depends_on: [simulator, zenoh]
    command: ["python", "-m", "autopilot.processes.autopilot_node", "--instance", "1", "--hil-host", "simulator", "--host", "0.0.0.0", "--gcs-host", "${GCS_HOST:-host.docker.internal}", "--start-reference", "0", "0", "${START_D:--20}", "--namespace", "${NAMESPACE:-default}", "--zenoh-router", "tcp/zenoh:7447"]
  formation1:
    <<: *image
    environment: *env
    depends_on: [zenoh]
    command: ["python", "-m", "autopilot.processes.formation_node", "--agent", "1", "--controller", "${CONTROLLER:-l1}", "--namespace", "${NAMESPACE:-default}", "--zenoh-router", "tcp/zenoh:7447"]
  formation2:
    <<: *image
    environment: *env
    depends_on: [zenoh]
    command: ["python", "-m", "autopilot.processes.formation_node", "--agent", "2", "--controller", "${CONTROLLER:-l1}", "--namespace", "${NAMESPACE:-default}", "--zenoh-router", "tcp/zenoh:7447"]
  gcs:
    <<: *image
    depends_on: [autopilot1, autopilot2, formation1, formation2]
    restart: "no"
    command: ["slung", "gcs", "fly", "--scenario", "${SCENARIO:-tc1}", "--gcs-host", "0.0.0.0", "--announce", "autopilot1:18570", "--announce", "autopilot2:18571", "--timeout", "300"]
volumes:
  world: {}
