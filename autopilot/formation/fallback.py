"""The formation's fallback chain (issue 12): a domain error is a flight event, never a crash.

Each formation step a node learns what it could compute (``needed``, the lowest level whose
computation succeeded this step) and flies the level its chain holds:

| level | name     | what the vehicle flies                                | Setpoint.mode        |
|-------|----------|-------------------------------------------------------|----------------------|
| 0     | nominal  | baseline + L1 with the swing feedback (Eqs. 27-42)    | MODE_L1 / _BASELINE  |
| 1     | no_swing | the same with zeta = zeta_dot = 0 (the swing estimate | mode + NO_SWING      |
|       |          | left its domain, or its inputs were unusable)         |                      |
| 2     | baseline | the baseline alone, L1 off and reset (an L1 output    | MODE_BASELINE        |
|       |          | was not finite), no swing feedback                    | + NO_SWING           |
| 3     | hover    | no formation setpoint: the autopilot holds position   | MODE_HOVER           |
|       |          | (:class:`HoverHold`; a formation output not finite)   |                      |

Degrading is immediate (the step that fails already flies the lower level). Recovering is
not: as PX4's EKF2 declares GNSS healthy again only once its checks have passed without a
break for a set time (``_min_gps_health_time_us``, 10 s there), a level is left only after
``RECOVER_S`` (1 s here, shorter for a formation flying at 100 Hz) of consecutive
steps that would all have allowed a better level, and then for the worst level any of them
needed. L1 restarts from rest (``L1Channel.reset``: the predictor takes the first state
again, Eq. 35); the swing estimator keeps running during the fallback, so its estimate is
current when it is used again.

Node 2 has no L1 of its own: it flies level 2 for every step whose L1 share is missing (node
1 withholds it from level 2 on), without a hysteresis of its own (node 1's applies).

Setpoint.mode is the header's flags byte (``autopilot/protocols/messages.py``: MODE_L1 0,
MODE_BASELINE 1, MODE_HOVER 2); bit ``NO_SWING`` (4) marks level 1. The autopilot tells each
change of the mode to its ground station (:func:`mode_change_text`: a STATUSTEXT), the
runner and the SITL's launcher count them from the same setpoint modes
(:func:`count_transitions`), so both report the same events.

Pure: no clock, no sockets; time comes from the step's stamp.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopilot.protocols.messages import MODE_BASELINE, MODE_HOVER, MODE_L1
from contract.timing import PERIOD_USEC

LEVEL_NOMINAL, LEVEL_NO_SWING, LEVEL_BASELINE, LEVEL_HOVER = 0, 1, 2, 3
LEVEL_NAMES = ("nominal", "no_swing", "baseline", "hover")
NO_SWING = 4  # Setpoint.mode bit: the swing feedback is dropped (level 1)
RECOVER_S = 1.0  # s of consecutive good formation steps before a better level is taken again
RECOVER_STEPS = round(RECOVER_S * 1e6 / PERIOD_USEC)  # 100 formation steps of 10 ms
HOLD_KP, HOLD_KD = 1.0, 2.0  # 1/s^2, 1/s: the position-hold law (critically damped at 1 rad/s)


def setpoint_mode(level: int, l1: bool) -> int:
    """Setpoint.mode of a node flying ``level`` (l1: the run's controller is "l1")."""
    if level >= LEVEL_HOVER:
        return MODE_HOVER
    base = MODE_L1 if (l1 and level < LEVEL_BASELINE) else MODE_BASELINE
    return base | (NO_SWING if level >= LEVEL_NO_SWING else 0)


def level_of(mode: int, l1: bool) -> int:
    """The level a Setpoint.mode says (inverse of :func:`setpoint_mode`)."""
    if mode & 3 == MODE_HOVER:
        return LEVEL_HOVER
    if l1 and mode & 3 == MODE_BASELINE:
        return LEVEL_BASELINE
    return LEVEL_NO_SWING if mode & NO_SWING else LEVEL_NOMINAL


def mode_change_text(old: int | None, new: int) -> tuple[str, str] | None:
    """(severity, STATUSTEXT <= 50 characters) for a vehicle whose formation Setpoint.mode went
    from ``old`` to ``new`` (None: the first setpoint; no text); None when nothing changed.
    Severities are MAVLink's MAV_SEVERITY names: CRITICAL for hover, WARNING for a lost
    feedback or L1, INFO for a recovery."""
    if old is None or old == new:
        return None
    if new & 3 == MODE_HOVER:
        return "CRITICAL", "formation fallback: hover, holding position"
    if old & 3 == MODE_HOVER:
        return "INFO", "formation setpoints back after hover"
    if old & 3 == MODE_L1 and new & 3 == MODE_BASELINE:
        return "WARNING", "formation fallback: baseline only, L1 off"
    if old & 3 == MODE_BASELINE and new & 3 == MODE_L1:
        return "INFO", "formation: L1 back"
    if new & NO_SWING and not old & NO_SWING:
        return "WARNING", "formation fallback: swing feedback dropped"
    return "INFO", "formation: swing feedback back"


@dataclass
class Transition:
    """One change of a chain's level at formation time t_s [s]."""
    t_s: float
    agent: int
    old: int
    new: int
    reason: str

    @property
    def degraded(self) -> bool:
        return self.new > self.old

    def text(self) -> str:
        """The event / log line."""
        verb = "falls back" if self.degraded else "recovers"
        return (f"formation {self.agent} {verb} to {LEVEL_NAMES[self.new]} (from {LEVEL_NAMES[self.old]})"
                + (f": {self.reason}" if self.reason else ""))


@dataclass
class FallbackChain:
    """The level one formation node flies (see the module docstring).

    agent: 1 or 2; recover_steps: consecutive steps allowing a better level before it is taken.
    ``entered[name]``: how often each level was entered; ``steps[name]``: formation steps flown
    at each level; ``recoveries``: how often a better level was taken again."""
    agent: int
    recover_steps: int = RECOVER_STEPS
    level: int = LEVEL_NOMINAL
    entered: dict = field(default_factory=lambda: {n: 0 for n in LEVEL_NAMES[1:]})
    steps: dict = field(default_factory=lambda: {n: 0 for n in LEVEL_NAMES[1:]})
    recoveries: int = 0
    last: Transition | None = None  # the transition of the last update (None: the level stayed)
    _good: int = 0  # consecutive steps that allowed a better level
    _worst: int = 0  # the worst level any of them needed

    def update(self, t_s: float, needed: int, reason: str = "") -> Transition | None:
        """This step could compute level ``needed`` (0..3; ``reason``: why not better); returns
        the transition it causes (None: the level stays; also kept as ``last``). Read ``level``
        for what to fly; call :meth:`flown` once per step after the last update."""
        if not LEVEL_NOMINAL <= needed <= LEVEL_HOVER:
            raise ValueError(f"fallback level {needed!r}: allowed 0..3")
        old = self.level
        out = None
        if needed > old:  # degrade at once
            self.level, self._good, self._worst = needed, 0, 0
            self.entered[LEVEL_NAMES[needed]] += 1
            out = Transition(t_s, self.agent, old, needed, reason)
        elif needed < old:
            self._good += 1
            self._worst = max(self._worst, needed)
            if self._good >= self.recover_steps:
                self.level = self._worst
                self._good, self._worst = 0, 0
                self.recoveries += 1
                out = Transition(t_s, self.agent, old, self.level,
                                 f"{self.recover_steps} good steps ({self.recover_steps * PERIOD_USEC * 1e-6:g} s)")
        else:
            self._good, self._worst = 0, 0
        self.last = out
        return out

    def flown(self) -> None:
        """Count one formation step flown at the current level."""
        if self.level > LEVEL_NOMINAL:
            self.steps[LEVEL_NAMES[self.level]] += 1

    def summary(self) -> dict:
        """{"level", "entered", "steps", "recoveries"} (indicators.json)."""
        return {"level": LEVEL_NAMES[self.level], "entered": dict(self.entered), "steps": dict(self.steps),
                "recoveries": self.recoveries}


def count_transitions(modes, l1: bool) -> dict:
    """{"entered": {level name: n}, "recoveries": n, "steps": {level name: n}} of one vehicle's
    sequence of Setpoint modes (in stamp order): what both the runner and the SITL report."""
    entered = {n: 0 for n in LEVEL_NAMES[1:]}
    steps = {n: 0 for n in LEVEL_NAMES[1:]}
    recoveries = 0
    prev = LEVEL_NOMINAL
    for m in modes:
        lv = level_of(int(m), l1)
        if lv > prev:
            entered[LEVEL_NAMES[lv]] += 1
        elif lv < prev:
            recoveries += 1
        if lv > LEVEL_NOMINAL:
            steps[LEVEL_NAMES[lv]] += 1
        prev = lv
    return {"entered": entered, "recoveries": recoveries, "steps": steps}


def mode_events(stamps_s, modes, agent: int, l1: bool) -> list[tuple[float, str]]:
    """(t [s], line) for each change of vehicle ``agent``'s setpoint level (stamp order)."""
    out = []
    prev = LEVEL_NOMINAL
    for t, m in zip(stamps_s, modes):
        lv = level_of(int(m), l1)
        if lv != prev:
            verb = "falls back" if lv > prev else "recovers"
            out.append((float(t), f"vehicle {agent} formation {verb} to {LEVEL_NAMES[lv]} (from {LEVEL_NAMES[prev]})"))
        prev = lv
    return out


class HoverHold:
    """What an autopilot flies on a formation setpoint of mode MODE_HOVER (or none at all): the
    position-hold law (``vehicle.position_hold_setpoint``) around the position it had when
    the hover began. The autopilot process and the in-process runner fly the same numbers.

    a_trim (3,) [m/s^2]: the setpoint that holds the vehicle at rest."""

    def __init__(self, a_trim):
        self.a_trim = np.asarray(a_trim, float)
        self.hold_position: np.ndarray | None = None

    @property
    def active(self) -> bool:
        return self.hold_position is not None

    def start(self, position) -> None:
        """Hold ``position`` (3,) NED [m] from now on."""
        self.hold_position = np.array(position, float)

    def stop(self) -> None:
        self.hold_position = None

    def setpoint(self, position, velocity) -> np.ndarray:
        """The hold's acceleration setpoint (3,) [m/s^2] at the estimated position and velocity."""
        from autopilot.control.vehicle import position_hold_setpoint
        return position_hold_setpoint(self.a_trim, HOLD_KP, HOLD_KD, self.hold_position, position, velocity)


class SetpointFollower:
    """The autopilot's end of the chain: what the vehicle flies from the formation Setpoint of
    a step (``setpoint``: its ``mode`` and ``accel``), or from none (None: the inbox went stale,
    a formation node stopped answering). A MODE_HOVER setpoint or none: the position hold
    (:class:`HoverHold`, from the position of the first such step); any other: its acceleration.
    Each change is told as (severity, STATUSTEXT, log line): the mode changes of
    :func:`mode_change_text`, "formation lost" and "formation setpoints back".

    a_trim (3,) [m/s^2]: the setpoint that holds the vehicle at rest."""

    def __init__(self, a_trim):
        self.hold = HoverHold(a_trim)
        self.mode: int | None = None  # the last setpoint's mode (None: none yet)
        self.stale = False  # the last step had no setpoint
        self.changes = 0  # how many changes were told

    def fly(self, t_s: float, setpoint, position, velocity) -> tuple[np.ndarray, list]:
        """(acceleration setpoint (3,) [m/s^2], [(severity, text, log line)]) for the step at t_s
        [s] with the vehicle's estimated position and velocity (3,) NED [m, m/s]."""
        notes = []
        if setpoint is None:
            if not self.stale:
                notes.append(("WARNING", "formation lost: holding position",
                              f"no formation setpoint at t = {t_s:.2f} s: holding position"))
            self.stale = True
            hover = True
        else:
            if self.stale:
                notes.append(("INFO", "formation setpoints back", f"formation setpoints back at t = {t_s:.2f} s"))
            self.stale = False
            said = mode_change_text(self.mode, int(setpoint.mode))
            if said is not None:
                notes.append((said[0], said[1], f"t = {t_s:.2f} s: {said[1]} (setpoint mode {self.mode} -> "
                              f"{setpoint.mode})"))
            self.mode = int(setpoint.mode)
            hover = setpoint.mode & 3 == MODE_HOVER
        self.changes += len(notes)
        if not hover:
            self.hold.stop()
            return setpoint.accel, notes
        if not self.hold.active:
            self.hold.start(position)
        return self.hold.setpoint(position, velocity), notes
