"""The in-process runner: the whole closed loop in one process, in the lockstep order of the SITL.

One plant step (2 ms) at a time (ARCHITECTURE.md, "One control period"):
 1. the world has advanced to t_k; its sensor frames are encoded as HIL_SENSOR / HIL_GPS
    fields and decoded back (the same numbers the SITL's MAVLink carries);
 2. each autopilot runs its estimator on them;
 3. every 5th step (100 Hz): the formation layer computes both setpoints (Agent 1 also the
    L1 layer for both), the mission updates the reference, scheduled faults and payload-mass
    events are applied, one log row is written;
 4. each autopilot runs its inner loops; its rotor commands go through the
    HIL_ACTUATOR_CONTROLS encoding;
 5. the world integrates to t_{k+1}.
Steps 1-2 and 4-5 are ``Lockstep.sense`` and ``Lockstep.actuate`` (``ground_station/inprocess/lockstep.py``,
the sequence the single-vehicle scenario flies too); step 3 is here: ``step_pair`` (the formation
nodes' kernel) on both agents' Zenoh ``Estimate``, then the log row.
Oracle modes (``nav="oracle"``, ``swing="oracle"``) replace estimates by the truth, for
comparison only.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from contract.hil import payload_mass_kg
from contract.timing import DECIMATION  # plant steps per formation step: 500 Hz / 100 Hz
from autopilot.formation import pointmass_model as pm
from autopilot.formation.core import FormationCore, FormationNodeCore, step_pair
from autopilot.formation.fallback import SetpointFollower
from autopilot.protocols.messages import Estimate, E_HOVER, E_INNOV, E_POS, E_QUAT, E_RATIO, E_VEL
from autopilot.nominal import PARAMS as NOMINAL
from autopilot.protocols.param_server import ParamServer
from autopilot.mission.executor import MissionExecutor, mission_options
from autopilot.control.vehicle import VehicleAutopilot, vehicle_options
from ground_station.reports.indicators import compute_indicators, fallback_event_lines, fallback_indicators
from ground_station.missions.mission_build import build_items, default_home
from ground_station.scenario import Scenario
from ground_station.reports.timeseries import C_HTE, TimeSeries, write_closed_loop_row
from ground_station.inprocess.lockstep import Lockstep
from simulator.plant.world_config import WorldConfig, build_world



@dataclass(frozen=True)
class _Setpoint:
    """What ``SetpointFollower.fly`` reads of a formation Setpoint: its mode and acceleration."""
    mode: int
    accel: np.ndarray


@dataclass
class RunResult:
    indicators: dict
    series: TimeSeries
    events: list
    wall_s: float




def mission_origin(home) -> tuple:
    """The autopilots' shared local NED origin from the mission's home (degE7 -> rad, as the
    autopilot parses it)."""
    return (math.radians(home.lat_e7 * 1e-7), math.radians(home.lon_e7 * 1e-7), float(home.alt_m))


def run_params(s: Scenario, params: dict | None = None) -> dict:
    """Every served parameter's value for a run of ``s``: the defaults, the scenario file's
    ``params``, then ``params`` (``--param``); names and ranges checked (ValueError naming them)."""
    given = {"MIS_WP_TOUT": s.timeout_s}  # the scenario's waypoint timeout (SPEC-NOTES §5)
    given.update(s.params)
    given.update(params or {})
    try:
        return dict(ParamServer(values=given).values)
    except KeyError as e:
        raise ValueError(f"{e.args[0]} (the served parameters are declared in autopilot/nominal.py, "
                         "control_params.py, estimator_params.py, hover_thrust.py and param_server.py)") from None


def run(s: Scenario, controller: str = "l1", seed: int = 1, *, nav: str = "ekf", swing: str = "estimator",
        progress: bool = False, unmatched: str = "dynamic", setpoint_delay: int | None = None,
        params: dict | None = None, forge: tuple | None = None, observer=None) -> RunResult:
    """Fly scenario ``s`` with ``controller`` ("baseline" | "l1"); returns indicators and the log.

    ``params``: parameter values by name (``--param``), over the scenario file's own; each acts
    where the SITL's processes apply it (vehicle, estimator, hover-thrust and control tables in
    the autopilots, formation gains and FORM_MASS_FF in the formation nodes, MIS_* in the mission).
    ``setpoint_delay``: formation periods between the estimates a setpoint is computed from and
    its use (FORM_SP_DELAY, default 1, as the autopilot process applies them); it overrides
    the parameter. ``forge``: (t [s], agent, offset (3,) [m]): the formation step stamped t uses
    that agent's estimate moved by offset, one forged sample (the formation nodes'
    ``--forge-estimate``; the mission keeps the true one, as in the SITL). ``observer``: called
    ``observer(k, row)`` with each complete row of the time series (row k, (N_COLUMNS,) float64,
    read only) as it is written (``slung run --live``: ``inprocess/live.py``); it sees the
    numbers, it changes none."""
    if nav not in ("ekf", "oracle"):
        raise ValueError(f"nav {nav!r}: allowed 'ekf' or 'oracle'")
    if swing not in ("estimator", "oracle"):
        raise ValueError(f"swing {swing!r}: allowed 'estimator' or 'oracle'")
    pv = run_params(s, params)
    if setpoint_delay is None:
        setpoint_delay = int(pv["FORM_SP_DELAY"])
    if setpoint_delay not in (0, 1):
        raise ValueError(f"setpoint_delay {setpoint_delay!r}: allowed 0 or 1 formation periods (FORM_SP_DELAY)")
    wall0 = time.perf_counter()
    values = {k: v for k, v in pv.items() if k in NOMINAL}  # what the formation nodes take
    values.update({"FORM_GAMMA_X": s.separation_ned_m[0], "FORM_GAMMA_Y": s.separation_ned_m[1]})
    mass_ff = values["FORM_MASS_FF"] > 0.5
    nodes = [FormationNodeCore(a, controller, values, unmatched) for a in (1, 2)]
    formation = nodes[0].core
    slot1, slot2 = formation.slots
    ref0 = np.array(s.start_reference_ned_m)
    world, trim = build_world(WorldConfig.from_scenario(s, seed))  # the plant, as the SITL simulator builds it
    plant = world.plant
    truth = plant.truth
    home = default_home()
    origin = mission_origin(home)
    m_nom = formation.gains.m
    aps = [VehicleAutopilot(i, origin, formation.trim_setpoint(i + 1, ref0), **vehicle_options(pv)) for i in range(2)]
    omega_max_nom = NOMINAL["ROT_OMEGA_MAX"].default

    # the mission as MAVLink carries it (degE7 waypoints), run by Agent 1's mission executor
    items = build_items(s, home)
    options = mission_options(pv)
    mission = MissionExecutor(items, origin, slot1, ref0, pv["MIS_WP_TOUT"], **options)
    mission.start(0.0)
    # MIS_ACC_MODE 2, 3 (the centre): Agent 2's estimate of the previous formation period
    # (autopilot 1 has it from Zenoh one period late), its start slot at first
    agent2_prev = (ref0 + slot2) if options["acceptance"].startswith("centre") else None
    faults = list(s.faults)
    events: list = []
    n_steps = int(round(s.duration_s / truth.dt))
    series = TimeSeries(n_steps // DECIMATION + 2)
    radius = float(truth.rotor_radius)
    r_ref, v_ref = ref0.copy(), np.zeros(3)
    node1, node2 = nodes
    home_alt_m = float(truth.home_alt_m)
    t_m = None
    last_print = -10.0
    ap1, ap2 = aps
    lockstep = Lockstep(world, aps, omega_max_nom, truth.omega_max, round(truth.dt * 1e6))
    step_usec = lockstep.step_usec  # HIL time_usec per plant step (2000)
    pending = None  # the setpoints computed at the last formation step (setpoint_delay 1)
    # the fallback chain (autopilot/formation/fallback.py): each node's Setpoint.mode per step,
    # and each autopilot's position hold on a MODE_HOVER setpoint (autopilot_node.py's)
    modes: tuple[list, list] = ([], [])
    mode_t: list = []
    hold_core = FormationCore("baseline", {k: values[k] for k in ("FORM_GAMMA_X", "FORM_GAMMA_Y")})  # the autopilot's
    followers = [SetpointFollower(hold_core.trim_setpoint(i + 1, ref0)) for i in range(2)]
    for k in range(n_steps + 1):
        t = lockstep.sense(k)  # the plant at t_k, its sensors through the HIL encoding to the estimators
        if k % DECIMATION == 0:
            # --- scheduled faults (the physical side; the SITL injects them over MAVLink) ---
            while faults and faults[0].t_s <= t + 1e-9:
                f = faults.pop(0)
                plant.set_rotor_health(f.vehicle - 1, f.motor, 1.0 - f.speed_loss)
                events.append((t, f"fault: vehicle {f.vehicle} motor {f.motor} loses {f.speed_loss:.0%} speed"))
            # --- what the flight software knows (the Zenoh Estimate of each agent) ---
            t_us = k * step_usec
            e1, e2 = ap1.formation_estimate(1, t_us), ap2.formation_estimate(2, t_us)
            if nav == "oracle":
                for i, e in enumerate((e1, e2)):
                    x = e.values
                    x[E_POS:E_POS + 3], x[E_VEL:E_VEL + 3] = plant.position(i), plant.velocity(i)
                    x[E_QUAT:E_QUAT + 4] = plant.quaternion(i)
            # --- mission / reference (Agent 1 runs the mission) ---
            r_ref, v_ref, ref_jump, mission_events = mission.update(t, e1.position, agent2_prev)
            if agent2_prev is not None:
                agent2_prev = e2.position
            for ev in mission_events:
                if ev.kind == "payload_mass":
                    # the simulator's side of MAV_CMD_USER_1: the mass its handler applies to the
                    # float32 param1 (contract.hil.payload_mass_kg), so both runs fly the same plant
                    plant.set_payload_mass(payload_mass_kg(ev.value))
                    events.append((t, f"item {ev.seq}: payload mass {ev.value:.0f} kg"))
                    if mass_ff:  # FORM_MASS_FF: the formation nodes read it from the Reference
                        node1.set_payload_mass(ev.value)
                        node2.set_payload_mass(ev.value)
                        events.append((t, f"trim forces for a {ev.value:.1f} kg payload (FORM_MASS_FF)"))
                elif ev.kind in ("reached", "timeout", "finished"):
                    events.append((t, f"item {ev.seq}: {ev.kind}"))
            if mission.finished and t_m is None and s.stop == "mission_complete":
                t_m = mission.finished_at_s
            # --- formation nodes: node 1 (baseline + L1 for both), then node 2 with its share
            # (a zero ref_jump is no jump), in one kernel call: the numbers of node1.step,
            # node2.step(share=...) in the formation node processes ---
            if forge is not None and t_us == round(forge[0] * 1e6):  # one forged sample (--forge-estimate)
                e = e1 if forge[1] == 1 else e2
                values = e.values.copy()  # a new sample: the mission's (agent2_prev) stays the true one
                values[E_POS:E_POS + 3] += np.asarray(forge[2], float)
                e = Estimate.from_values(e.agent, e.time_usec, values, e.seq)
                e1, e2 = (e, e2) if forge[1] == 1 else (e1, e)
            oracle = None
            if swing == "oracle":
                r_l, v_l = plant.payload_position(), plant.payload_velocity()
                r1t, r2t = plant.position(0), plant.position(1)
                oracle = (pm.swing_angle(r1t, r2t, r_l),
                          pm.swing_rate(r1t, r2t, r_l, plant.velocity(0), plant.velocity(1), v_l))
            res = step_pair(node1, node2, t, e1, e2, r_ref, v_ref, ref_jump, oracle)  # a_1, l1_1, l1_2, a_2
            mode = (node1.setpoint_mode(), node2.setpoint_mode(share_missing=node1.level >= 2))
            for node in nodes:  # a fallback or a recovery (the node process logs it; the events come
                node.transitions.clear()  # from the setpoint modes below, as the SITL's launcher has them)
            mode_t.append(t)
            modes[0].append(mode[0])
            modes[1].append(mode[1])
            # --- the log row: truth and estimates at t_k, the setpoints, L1 forces and swing used ---
            zeta_used = (node1.zeta, node1.zeta_dot) if oracle is None else oracle
            row = series.next_row()
            finite = write_closed_loop_row(series.data, row, t, r_ref, v_ref, plant.x, plant.aux, plant.payload_mass,
                                           e1.position, e1.velocity, ap1.estimator.quat, e2.position, e2.velocity,
                                           ap2.estimator.quat, res[0], res[3], res[1], res[2], m_nom,
                                           zeta_used[0], zeta_used[1], home_alt_m, radius, mission.waypoint_index)
            series.n = row + 1
            log_row = series.data[row]
            for (c_ht, c_ratio, c_innov), e in zip(C_HTE, (e1, e2)):  # what the Estimates carry in the SITL
                x = e.values
                log_row[c_ht], log_row[c_ratio], log_row[c_innov] = x[E_HOVER], x[E_RATIO], x[E_INNOV]
            if observer is not None:
                observer(row, log_row)
            now = (_Setpoint(mode[0], res[0]), _Setpoint(mode[1], res[3]))
            fly = now if setpoint_delay == 0 else pending  # else the previous step's (the trim at step 0)
            if fly is not None:  # what each autopilot process flies from it (a MODE_HOVER setpoint: its hold)
                for ap, follower, sp, e in zip(aps, followers, fly, (e1, e2)):
                    ap.set_accel_setpoint(follower.fly(t, sp, e.position, e.velocity)[0])
            pending = now
            if progress and t - last_print >= 10.0:
                last_print = t
                print(f"  t = {t:6.1f} s / {s.duration_s:.0f} s", file=sys.stderr, flush=True)
            if t_m is not None:
                break
            if not finite:
                raise RuntimeError(f"run: the plant state became non-finite at t = {t:.3f} s")
        if k == n_steps:
            break
        lockstep.actuate(t)  # inner loops, HIL_ACTUATOR_CONTROLS, the plant to t_{k+1}
    if t_m is None:
        t_m = s.duration_s if s.stop == "fixed" else float(series.column("t")[-1])
    data = series.arrays()
    ind = compute_indicators(data["t"], data["r1"], data["r2"], data["v1"], data["v2"], data["r_ref"],
                             data["v_ref"], np.array(slot1), np.array(slot2), data["shaft_power_1"],
                             data["ideal_power_1"], t_m)
    ind.update({"scenario": s.name, "controller": controller, "seed": seed, "nav": nav, "swing": swing,
                "waypoints_timed_out": len(mission.timed_out), "mission_finished": bool(mission.finished),
                "swing_dropped_steps": node1.swing_dropped})
    ind.update(fallback_indicators(mode_t, modes, controller == "l1"))
    events = sorted(events + fallback_event_lines(mode_t, modes, controller == "l1"), key=lambda e: e[0])
    return RunResult(ind, series, events, time.perf_counter() - wall0)
