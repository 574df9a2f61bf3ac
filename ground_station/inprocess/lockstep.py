"""The lockstep order of one 2 ms plant step, once, for every in-process loop.

ARCHITECTURE.md, "One control period": the simulator has the plant at t_k and sends each
autopilot its sensor messages stamped t_k; each autopilot runs its estimator; (every 5th step,
the formation step: the caller's part); each autopilot runs attitude, rate and allocation and
answers HIL_ACTUATOR_CONTROLS; the simulator integrates to t_{k+1}. :class:`Lockstep` is that
order with the same wire encodings as the SITL (``simulator.process.hil_codec`` /
``autopilot.protocols.hil_decode`` kernels: the float32 and integer values of the pymavlink
messages) in two calls around the caller's formation step:

    t = lockstep.sense(k)     plant at t_k -> HIL_SENSOR / HIL_GPS -> both estimators
    ...                       every DECIMATION-th step: setpoints (runner, guidance)
    lockstep.actuate(t)       inner loops -> HIL_ACTUATOR_CONTROLS -> plant to t_{k+1}

Used by the formation runner (``runner.run``), the single-vehicle scenario
(``single_vehicle.Lockstep.run``) and ``benchmarks/bench_inner_loop.py``. The SITL processes
are the distributed version of the same order.
"""
from __future__ import annotations

import numpy as np

from contract.compiled import bind_on_first_call
from autopilot.protocols.hil_decode import decode_hil_gps, encode_actuator_controls
from contract.hil import N_SENSOR_VALUES
from simulator.process.hil_codec import decode_actuator_controls_pair, encode_hil_gps, encode_hil_sensor_pair


class Lockstep:
    """Both vehicles' HIL exchange with the plant, in the SITL's order.

    world: ``simulator.plant.world.World``; autopilots: the two ``VehicleAutopilot`` (row i =
    vehicle i); omega_max_nom [rad/s]: the autopilots' full-scale rotor speed (nominal.py
    ROT_OMEGA_MAX, what they encode with); omega_max_true [rad/s]: the plant's (what the
    simulator decodes with); step_usec: HIL time_usec per plant step (2000 for 2 ms).
    """

    def __init__(self, world, autopilots, omega_max_nom: float, omega_max_true: float, step_usec: int):
        self.world = world
        self.autopilots = tuple(autopilots)
        self.omega_max_nom = float(omega_max_nom)
        self.omega_max_true = float(omega_max_true)
        self.step_usec = int(step_usec)
        self._frames = [suite.frames for suite in world.suites]  # (1,) records that sense() fills
        self._sensor = np.zeros((2, N_SENSOR_VALUES), dtype=np.float32)  # HIL_SENSOR values, row = vehicle
        self._controls = np.zeros((2, 16), dtype=np.float32)  # HIL_ACTUATOR_CONTROLS.controls, row = vehicle
        # rotor speeds the plant receives [rad/s]: decoded straight into the plant's held commands
        # (Plant.rotor_cmd, a view into its buffer), then World.step() integrates with them
        self._cmd = world.plant.rotor_cmd
        # the rows and bound methods each step uses, made once (a plant step costs ~100 us in all)
        self._rows = (self._sensor[0], self._sensor[1], self._controls[0], self._controls[1])
        ap1, ap2 = self.autopilots
        # every kernel of the step through its compiled entry after its first call
        # (contract.compiled): the arguments are these fixed buffers and the objects' own arrays
        for ap in self.autopilots:
            ap.bind_kernels()
        self._encode_sensor_pair = bind_on_first_call(self, "_encode_sensor_pair", encode_hil_sensor_pair)
        self._decode_controls_pair = bind_on_first_call(self, "_decode_controls_pair", decode_actuator_controls_pair)
        self._calls = (world.sense, ap1.on_hil_sensor, ap2.on_hil_sensor, ap1.control_hil, ap2.control_hil,
                       world.step)

    def time_s(self, k: int) -> float:
        """t_k [s] of plant step k, from its time_usec as the autopilot process has it."""
        return (k * self.step_usec) * 1e-6

    def sense(self, k: int) -> float:
        """The plant is at step k: its sensor frames as HIL_SENSOR (and HIL_GPS when a fix is
        due) to both autopilots' estimators. Returns t_k [s]."""
        t = (k * self.step_usec) * 1e-6
        world_sense, sensor_1_in, sensor_2_in = self._calls[:3]
        sensor_1, sensor_2 = self._rows[:2]
        frames = world_sense()
        flags_1, gnss_1, flags_2, gnss_2 = self._encode_sensor_pair(self._frames[0], self._frames[1], self._sensor)
        sensor_1_in(t, sensor_1, flags_1)
        if gnss_1:
            self.autopilots[0].on_gps(t, decode_hil_gps(encode_hil_gps(frames[0])[1]))
        sensor_2_in(t, sensor_2, flags_2)
        if gnss_2:
            self.autopilots[1].on_gps(t, decode_hil_gps(encode_hil_gps(frames[1])[1]))
        return t

    def actuate(self, t: float, attitude=None) -> None:
        """Both autopilots' inner loops after the sample of t [s], their HIL_ACTUATOR_CONTROLS
        decoded by the simulator, the plant integrated one step. ``attitude``: per vehicle
        (quat (4,), body rate (3,) rad/s) to fly on instead of the estimates (oracle runs only)."""
        calls = self._calls
        if attitude is None:
            rows = self._rows
            calls[3](t, self.omega_max_nom, rows[2])
            calls[4](t, self.omega_max_nom, rows[3])
        else:
            for i, (ap, (q, rate)) in enumerate(zip(self.autopilots, attitude)):
                self._controls[i] = encode_actuator_controls(ap.control(t, q, rate), self.omega_max_nom)
        self._decode_controls_pair(self._controls, self.omega_max_true, self._cmd)
        calls[5]()
