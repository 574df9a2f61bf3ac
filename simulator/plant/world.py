"""The simulated world of one run: the plant, its air and each vehicle's sensors.

This is what the simulator process (HIL server) and the in-process runner both drive:
``sense()`` gives the sensor frames at t_k, ``step(rotor_cmd)`` integrates to t_{k+1}.
``sense()`` samples both vehicles in one numba call (``simulator.plant.world_kernel.sense_both``,
the same ``sensors_step`` per vehicle as ``SensorSuite.step``); the suites draw their noise
chunks themselves when step k enters a new chunk.
"""
from __future__ import annotations

import numpy as np

from contract.compiled import bind_on_first_call
from simulator.plant import layout
from simulator.plant.plant import Plant
from simulator.plant.sensors import make_suites
from simulator.plant.truth import TRUTH, Truth
from simulator.plant.wind import WindField
from simulator.plant.world_kernel import sense_both


class World:
    """Plant + air + sensors, stepped in lockstep (one 2 ms step per call).

    truth: true constants; state, rotor_cmd: initial plant state (48,) and commands (2, 8);
    seed: one integer from which the air and every sensor stream are derived (independent
    children of ``numpy.random.SeedSequence(seed)``); wind: a ``WindField`` (default still air).
    """

    def __init__(self, truth: Truth = TRUTH, state=None, rotor_cmd=None, *, seed: int = 1,
                 wind: WindField | None = None, payload_mass: float | None = None, **physics):
        ss = np.random.SeedSequence(seed)
        wind_seed, sensor_seed = (int(c.generate_state(1)[0]) for c in ss.spawn(2))
        self.wind = wind if wind is not None else WindField(wind_seed, truth=truth)
        self.plant = Plant(truth, state, rotor_cmd=rotor_cmd, payload_mass=payload_mass,
                           wind=self.wind, **physics)
        self.suites = make_suites(truth, sensor_seed)
        if [s.offset for s in self.suites] != [layout.vehicle_offset(i) for i in range(2)]:
            raise ValueError("World: expected one sensor suite per vehicle, in vehicle order")
        self.dt = truth.dt
        self._frame_pair = tuple(s.frame for s in self.suites)  # the records sense() fills, fixed
        self._refill_k = 0  # first step index of a sensor noise chunk not drawn yet
        # sense_both through its compiled entry after the first call (contract.compiled): the
        # arguments are the plant's and the suites' own arrays, of fixed types
        self._sense_both = bind_on_first_call(self, "_sense_both", sense_both)

    @property
    def k(self) -> int:
        return self.plant.k

    @property
    def t(self) -> float:
        return self.plant.t

    def sense(self):
        """Sensor frames of both vehicles at t_k: a tuple of the two records, the same objects
        every call (overwritten by the next call)."""
        p = self.plant
        k = p.k
        s0, s1 = self.suites
        if k >= self._refill_k:  # SensorSuite.step: refill(k) before sampling
            s0.refill(k)
            s1.refill(k)
            self._refill_k = min((s._chunk + 1) * s.chunk_steps for s in self.suites)
        self._sense_both(k, p.x, p._aux, s0.frames, s0.params_array, s0.noise, s0.gm_state,
                   s1.frames, s1.params_array, s1.noise, s1.gm_state)
        return self._frame_pair

    def step(self, rotor_cmd: np.ndarray | None = None) -> None:
        """Integrate one step with ``rotor_cmd`` (2, 8) rad/s held."""
        self.plant.step(rotor_cmd)
