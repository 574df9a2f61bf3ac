"""The plant as one object: state, held inputs, air, and one call per 2 ms step.

Order of one step (ARCHITECTURE.md, "One control period"): at t_k the plant has evaluated
its state derivative (diagnostics such as the specific force, cable tensions and shaft
power at t_k, which the sensors read); the caller then gives the rotor commands, and
``step()`` integrates to t_{k+1} with RK4, updates the air for t_{k+1} and evaluates the
derivative there. Time is the integer step index k; t = k * dt. No clock, no sockets.

With no air or a ``WindField`` the whole step is one numba call
(``simulator.plant.world_kernel.plant_step``); the wind's noise chunks and gust values stay
computed by the same Python code as in ``WindField.sample``. Any other air model (an object
with ``sample``) goes through the plain composition ``rk4_step`` + ``sample`` + ``derivative``.
"""
from __future__ import annotations

import math

import numpy as np

from contract.compiled import bind_on_first_call
from contract.hil import MASS_MAX_KG, MASS_MIN_KG
from simulator.plant import layout
from simulator.plant.dynamics import (AUX_CABLE_FORCE, AUX_CABLE_TENSION, AUX_SHAFT_POWER, AUX_SPECIFIC_FORCE, AUX_SPECIFIC_FORCE_NED, AUX_ANGULAR_ACCEL, AUX_THRUST, AUX_TORQUE,
                                derivative)
from simulator.plant.integrator import patch_rotor_rates, rk4_step
from simulator.plant.truth import TRUTH, Truth, plant_record
from simulator.plant.turbulence import N_STATE, N_WHITE
from simulator.plant.wind import B_SIZE, CFG_BASE, CFG_SIZE, CHUNK, O_SIZE, T_EPS, WindField
from simulator.plant.world_kernel import (B_DT, B_GATE_HI, B_GATE_LO, B_MASS, BUF_SIZE, buffer_view,
                                    plant_step)

N_BODIES = 3  # vehicle 1, vehicle 2, payload (rows of the wind arrays)
_VS = layout.VEHICLE_SIZE
GUST_MARGIN = 1.0  # s, gust values are recomputed from this long before to after the gusts


def _buffer_property(view: str, doc: str) -> property:
    """An array attribute backed by the view ``view`` into ``Plant._buf``; assigning copies in."""
    def get(self):
        return getattr(self, view)

    def assign(self, value):
        getattr(self, view)[...] = value

    return property(get, assign, doc=doc)


class Plant:
    """Two octarotors, two cables and a payload, stepped at ``truth.dt``.

    Parameters
    ----------
    truth: the true constants (``simulator.plant.truth.Truth``).
    state: (48,) initial state (see ``simulator.plant.layout``); e.g. from ``simulator.plant.trim.hover_trim``.
    rotor_cmd: (2, 8) initial rotor speed commands [rad/s] (default: the state's rotor speeds).
    wind: optional air model with ``sample(k, t, positions (3, 3), velocities (3, 3))`` returning
        ``(wind_lin (3, 3) m/s NED, wind_ang (3, 3) rad/s NED)`` for vehicle 1, vehicle 2, payload.
    aero, rotors, gravity, vehicles_fixed: physics switches for verification runs.
    """

    def __init__(self, truth: Truth = TRUTH, state: np.ndarray | None = None, *,
                 rotor_cmd: np.ndarray | None = None, payload_mass: float | None = None,
                 wind=None, aero: bool = True, rotors: bool = True, gravity: bool = True,
                 vehicles_fixed: bool = False):
        self.truth = truth
        self.record = plant_record(truth, aero=aero, rotors=rotors, gravity=gravity,
                                   vehicles_fixed=vehicles_fixed)
        self.dt = truth.dt
        self.k = 0
        if state is None:
            raise ValueError("Plant: an initial state is required (see simulator.plant.trim.hover_trim)")
        self.x = np.array(state, dtype=float)
        if self.x.shape != (layout.STATE_SIZE,):
            raise ValueError(f"Plant: state has shape {self.x.shape}; expected ({layout.STATE_SIZE},)")
        # every array the step kernel uses lives in one flat buffer (world_kernel.BUF_FIELDS)
        self._buf = np.zeros(BUF_SIZE)
        self._cmd = buffer_view(self._buf, "rotor_cmd")
        self._health = buffer_view(self._buf, "health")
        self._wind_lin = buffer_view(self._buf, "wind_lin")
        self._wind_ang = buffer_view(self._buf, "wind_ang")
        self._lam = buffer_view(self._buf, "lam")
        self._aux = buffer_view(self._buf, "aux")
        self._aux_scratch = buffer_view(self._buf, "aux_scratch")
        self._k1 = buffer_view(self._buf, "k1")
        self._buf[B_DT] = self.dt
        if rotor_cmd is None:
            for i in range(2):
                self._cmd[i] = self.rotor_speeds(i)
        else:
            self._cmd[:] = rotor_cmd
        self._health[:] = 1.0
        self.payload_mass = truth.payload_mass if payload_mass is None else _checked_mass(payload_mass)
        self.wind = wind
        self._lam[:] = 0.08
        # plant_step through its compiled entry after the first call (contract.compiled): the
        # arguments are this object's own arrays, of fixed types
        self._plant_step = bind_on_first_call(self, "_plant_step", plant_step)
        self._init_fast_air(wind)
        self._update_air()
        self._k1[:] = self._evaluate()

    # the buffer's pieces: views, updated in place; assigning copies into the buffer
    rotor_cmd = _buffer_property("_cmd", "(2, 8) rad/s, rotor speed commands held over the step")
    health = _buffer_property("_health", "(2, 8) delivered fraction of each rotor's limited command")
    wind_lin = _buffer_property("_wind_lin", "(3, 3) m/s NED, air velocity at vehicle 1, vehicle 2, "
                                "payload at t")
    wind_ang = _buffer_property("_wind_ang", "(3, 3) rad/s NED, air angular velocity of the same "
                                "bodies at t")
    lam = _buffer_property("_lam", "(2, 8) rotor inflow ratios, warm starts of the rotor solver")
    aux = _buffer_property("_aux", "(2, AUX_SIZE) diagnostics at t (simulator.plant.dynamics AUX_*)")

    @property
    def payload_mass(self) -> float:
        """kg, payload mass (change it with ``set_payload_mass``)."""
        return self._payload_mass

    @payload_mass.setter
    def payload_mass(self, m: float) -> None:
        self._payload_mass = float(m)
        self._buf[B_MASS] = self._payload_mass

    def _init_fast_air(self, wind) -> None:
        """Decide whether ``step`` runs as one kernel, and hold what the kernel needs."""
        self._fast = wind is None or type(wind) is WindField
        self._air = type(wind) is WindField
        if self._air:
            w = wind.turbulence_window
            # WindField._advance: gate 1 for w[0] - T_EPS <= t <= w[1] + T_EPS
            self._buf[B_GATE_LO], self._buf[B_GATE_HI] = ((math.inf, -math.inf) if w is None
                                                          else (w[0] - T_EPS, w[1] + T_EPS))
            gusts = wind._gusts  # (t_start - T_EPS, t_end + T_EPS, Gust)
            self._gust_span = ((min(g[0] for g in gusts) - GUST_MARGIN,
                                max(g[1] for g in gusts) + GUST_MARGIN) if gusts else None)
        else:
            self._buf[B_GATE_LO], self._buf[B_GATE_HI] = math.inf, -math.inf
            self._gust_span = None
        # the WindField's arrays the kernel updates in place (allocated once by WindField)
        self._air_arrays = ((wind.x, wind._white, wind._body, wind._cfg, wind._out) if self._air else None)
        # placeholders of the right types for steps without the kernel's air update (not read)
        self._no_air = (np.zeros((N_BODIES, N_STATE)), np.zeros((N_BODIES, 1, N_WHITE)),
                        np.zeros((N_BODIES, B_SIZE)), np.zeros(CFG_SIZE),
                        np.zeros((N_BODIES, O_SIZE)))

    # ------------------------------------------------------------------ stepping
    @property
    def t(self) -> float:
        """Simulated time [s] = k * dt."""
        return self.k * self.dt

    def step(self, rotor_cmd: np.ndarray | None = None) -> None:
        """Hold ``rotor_cmd`` (2, 8) [rad/s] (or the previous one) and integrate one dt."""
        if rotor_cmd is not None:
            self._cmd[:] = rotor_cmd
        if not self._fast:
            self._step_composed()
            return
        k = self.k + 1
        wind = self.wind
        # the kernel updates the air only when this is the WindField's next step (else sample)
        air = self._air and wind.k == k - 1
        if air:
            t = k * self.dt
            # WindField._advance, Python part: steady + gust wind, then a new chunk of draws
            span = self._gust_span
            if span is not None and span[0] <= t <= span[1]:
                base = wind._base_tuple(t)
                if base != wind._base_last:
                    cfg = wind._cfg
                    cfg[CFG_BASE] = base[0]
                    cfg[CFG_BASE + 1] = base[1]
                    cfg[CFG_BASE + 2] = base[2]
                    wind._base_last = base
            j = wind._j
            if j == CHUNK:
                for i in range(N_BODIES):
                    wind.rngs[i].standard_normal(out=wind._white[i])
                wind._j = j = 0
            ax, white, body, cfg, out = self._air_arrays
        else:
            ax, white, body, cfg, out = self._no_air
            j = 0
        do_k1 = air or wind is None
        xn = np.empty(layout.STATE_SIZE)  # a new array per step, as rk4_step returns
        self._plant_step(self.x, xn, self._buf, self.record, k, air, do_k1, ax, white, j, body, cfg, out)
        self.x = xn
        self.k = k
        if air:
            wind._j = j + 1
            wind.k = k
        elif not do_k1:  # a WindField stepped by someone else: its own sample() call
            self._update_air()
            self._k1[:] = self._evaluate()

    def _step_composed(self) -> None:
        """The plain composition of the cores (any air model with ``sample``)."""
        r = self.record
        patch_rotor_rates(self._k1, self.x, self._cmd, self._health, r)
        self.x = rk4_step(self.x, self._k1, self.dt, self._cmd, self._health, self.payload_mass,
                          self._wind_lin, self._wind_ang, r, self._lam, self._aux_scratch)
        self.k += 1
        self._update_air()
        self._k1[:] = self._evaluate()

    def run(self, n_steps: int) -> None:
        """``n_steps`` steps with the rotor commands held."""
        for _ in range(n_steps):
            self.step()

    def derivative(self) -> np.ndarray:
        """(48,) state derivative at the current state, commands and air (a copy)."""
        return self._k1.copy()

    def _evaluate(self) -> np.ndarray:
        return derivative(self.x, self._cmd, self._health, self.payload_mass, self._wind_lin,
                          self._wind_ang, self.record, self._lam, self._aux)

    def _update_air(self) -> None:
        if self.wind is None:
            return
        x = self.x
        pos = np.empty((N_BODIES, 3))
        vel = np.empty((N_BODIES, 3))
        for i in range(2):
            o = i * _VS
            pos[i] = x[o + layout.POS:o + layout.POS + 3]
            vel[i] = x[o + layout.VEL:o + layout.VEL + 3]
        pos[2] = x[layout.PAYLOAD_POS:layout.PAYLOAD_POS + 3]
        vel[2] = x[layout.PAYLOAD_VEL:layout.PAYLOAD_VEL + 3]
        self._wind_lin[:], self._wind_ang[:] = self.wind.sample(self.k, self.t, pos, vel)

    # ------------------------------------------------------------------ events
    def set_payload_mass(self, mass_kg: float) -> None:
        """Change the payload's mass [kg] from now on; position and velocity are unchanged."""
        self.payload_mass = _checked_mass(mass_kg)
        self._k1[:] = self._evaluate()

    def set_rotor_health(self, vehicle: int, rotor: int, delivered_fraction: float) -> None:
        """Rotor ``rotor`` (1..8) of ``vehicle`` (0, 1) turns at ``delivered_fraction`` of its command."""
        if vehicle not in (0, 1):
            raise ValueError(f"vehicle {vehicle}: allowed 0 or 1")
        if not 1 <= rotor <= layout.N_ROTORS:
            raise ValueError(f"rotor {rotor}: allowed 1..{layout.N_ROTORS}")
        f = float(delivered_fraction)
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"rotor delivered fraction {f}: allowed [0, 1]")
        self._health[vehicle, rotor - 1] = f

    # ------------------------------------------------------------------ truth accessors
    # (copies, so that a caller's array does not change with the next step)
    def position(self, i: int) -> np.ndarray:
        """(3,) m, CG position of vehicle i, NED."""
        o = i * _VS + layout.POS
        return self.x[o:o + 3].copy()

    def velocity(self, i: int) -> np.ndarray:
        """(3,) m/s, CG velocity of vehicle i, NED."""
        o = i * _VS + layout.VEL
        return self.x[o:o + 3].copy()

    def quaternion(self, i: int) -> np.ndarray:
        """(4,) attitude of vehicle i, body FRD -> NED, [w, x, y, z]."""
        o = i * _VS + layout.QUAT
        return self.x[o:o + 4].copy()

    def body_rates(self, i: int) -> np.ndarray:
        """(3,) rad/s, angular velocity of vehicle i, body FRD."""
        o = i * _VS + layout.RATE
        return self.x[o:o + 3].copy()

    def rotor_speeds(self, i: int) -> np.ndarray:
        """(8,) rad/s, rotor speeds of vehicle i."""
        o = i * _VS + layout.ROTOR
        return self.x[o:o + layout.N_ROTORS].copy()

    def payload_position(self) -> np.ndarray:
        """(3,) m, payload position, NED."""
        return self.x[layout.PAYLOAD_POS:layout.PAYLOAD_POS + 3].copy()

    def payload_velocity(self) -> np.ndarray:
        """(3,) m/s, payload velocity, NED."""
        return self.x[layout.PAYLOAD_VEL:layout.PAYLOAD_VEL + 3].copy()

    def specific_force(self, i: int) -> np.ndarray:
        """(3,) m/s^2, non-gravitational force per unit mass at the CG of vehicle i, body FRD, at t."""
        return self._aux[i, AUX_SPECIFIC_FORCE:AUX_SPECIFIC_FORCE + 3].copy()

    def specific_force_ned(self, i: int) -> np.ndarray:
        """(3,) m/s^2, the same specific force in NED axes, at t."""
        return self._aux[i, AUX_SPECIFIC_FORCE_NED:AUX_SPECIFIC_FORCE_NED + 3].copy()

    def angular_acceleration(self, i: int) -> np.ndarray:
        """(3,) rad/s^2, body FRD, at t."""
        return self._aux[i, AUX_ANGULAR_ACCEL:AUX_ANGULAR_ACCEL + 3].copy()

    def cable_tension(self, i: int) -> float:
        """N, tension in vehicle i's cable at t (0 when slack)."""
        return float(self._aux[i, AUX_CABLE_TENSION])

    def cable_force(self, i: int) -> np.ndarray:
        """(3,) N, force of the cable on vehicle i, NED, at t."""
        return self._aux[i, AUX_CABLE_FORCE:AUX_CABLE_FORCE + 3].copy()

    def shaft_power(self, i: int) -> float:
        """W, sum of Q_j Omega_j over vehicle i's rotors at t (Eq. (48) integrand)."""
        return float(self._aux[i, AUX_SHAFT_POWER])

    def rotor_thrusts(self, i: int) -> np.ndarray:
        """(8,) N, rotor thrusts of vehicle i at t."""
        return self._aux[i, AUX_THRUST:AUX_THRUST + layout.N_ROTORS].copy()

    def rotor_torques(self, i: int) -> np.ndarray:
        """(8,) N m, rotor aerodynamic torques of vehicle i at t."""
        return self._aux[i, AUX_TORQUE:AUX_TORQUE + layout.N_ROTORS].copy()


def _checked_mass(mass_kg) -> float:
    m = float(mass_kg)
    if not (MASS_MIN_KG <= m <= MASS_MAX_KG):
        raise ValueError(f"payload mass {m} kg outside the allowed range [{MASS_MIN_KG:g}, {MASS_MAX_KG:g}] kg")
    return m
