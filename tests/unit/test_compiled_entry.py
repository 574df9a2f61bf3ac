"""contract.compiled: a kernel called through its compiled entry gives the dispatcher's bits,
and the in-process lockstep flown with every kernel bound equals the same flight through the
dispatchers (the results of ``slung run`` do not depend on the shortcut)."""
import numpy as np
import pytest
from numba import njit

from contract.compiled import bind_on_first_call, entry_point

pytestmark = pytest.mark.unit


@njit(cache=False)
def _kernel(x, out, scale, n):
    """A kernel with an array, a float and an int argument: out = sqrt(x) * scale + n."""
    for i in range(x.shape[0]):
        out[i] = np.sqrt(x[i]) * scale + n
    return out[0]


class _Owner:
    pass


def test_entry_point_gives_the_dispatchers_bits():
    x = np.random.default_rng(3).uniform(0.0, 10.0, 64)
    a, b = np.empty(64), np.empty(64)
    first = _kernel(x, a, 1.7, 2)
    ep = entry_point(_kernel, (x, a, 1.7, 2))
    assert ep is not _kernel  # the compiled overload was found
    second = ep(x, b, 1.7, 2)
    assert first == second
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))  # bit for bit (0 differing words)


def test_unknown_signature_falls_back_to_the_dispatcher():
    x = np.ones(3, dtype=np.float32)  # never called with float32: no overload under these types
    assert entry_point(_kernel, (x, np.empty(3), 1.0, 0)) is _kernel


def test_bind_on_first_call_rebinds_the_attribute_once():
    owner = _Owner()
    owner.k = bind_on_first_call(owner, "k", _kernel)
    x, out = np.full(4, 4.0), np.empty(4)
    assert owner.k(x, out, 0.5, 1) == pytest.approx(2.0, abs=0.0)  # sqrt(4) * 0.5 + 1, exact in binary
    bound = owner.k
    assert bound is entry_point(_kernel, (x, out, 0.5, 1))  # the attribute is now the entry itself
    assert owner.k(x, out, 0.25, 3) == pytest.approx(3.5, abs=0.0)  # sqrt(4) * 0.25 + 3


def _fly(bind: bool, seconds: float = 0.6):
    """tc1's lockstep (no formation layer: the trim setpoints held) for ``seconds``; returns the
    plant state and both estimators' states, bound (the default) or through the dispatchers."""
    from autopilot.control.vehicle import VehicleAutopilot
    from autopilot.nominal import PARAMS as NOMINAL
    from ground_station.inprocess.lockstep import Lockstep
    from ground_station.inprocess.runner import mission_origin
    from ground_station.missions.mission_build import default_home
    from ground_station.scenario import load_scenario
    from simulator.plant.world_config import WorldConfig, build_world
    s = load_scenario("tc1")
    world, _ = build_world(WorldConfig.from_scenario(s, 4))
    plant = world.plant
    m = plant.truth.mass
    a0 = np.array([0.0, 0.0, -plant.truth.payload_mass * 9.80665 / (2.0 * m)])  # half the payload each
    aps = [VehicleAutopilot(i, mission_origin(default_home()), a0) for i in range(2)]
    if not bind:  # undo the bindings Lockstep makes: every call through the numba dispatchers
        orig = VehicleAutopilot.bind_kernels
        VehicleAutopilot.bind_kernels = lambda self: None
    try:
        ls = Lockstep(world, aps, NOMINAL["ROT_OMEGA_MAX"].default, plant.truth.omega_max, 2000)
    finally:
        if not bind:
            VehicleAutopilot.bind_kernels = orig
    if not bind:
        from simulator.plant.world_kernel import plant_step, sense_both
        from simulator.process.hil_codec import decode_actuator_controls_pair, encode_hil_sensor_pair
        plant._plant_step, world._sense_both = plant_step, sense_both
        ls._encode_sensor_pair, ls._decode_controls_pair = encode_hil_sensor_pair, decode_actuator_controls_pair
    for k in range(int(round(seconds / 0.002))):
        ls.actuate(ls.sense(k))
    return np.concatenate([plant.x] + [ap.estimator.x for ap in aps] + [ap.estimator.P.ravel() for ap in aps])


def test_bound_lockstep_flies_the_dispatchers_numbers():
    """0.6 s of tc1 (a GNSS fix at 0.1 s initialises the estimators, so predict, fusion and the
    inner loops all run) with and without the bound entries: every word of the plant state and
    of both filters equal (0 differing of 48 + 2 x (16 + 225))."""
    bound, plain = _fly(True), _fly(False)
    assert bound.shape == plain.shape == (48 + 2 * (16 + 225),)
    assert int(np.count_nonzero(bound.view(np.uint64) != plain.view(np.uint64))) == 0
    assert np.all(np.isfinite(bound))
