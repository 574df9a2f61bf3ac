"""The import rule of ARCHITECTURE.md: simulator and autopilot never import each other; both
may import the contract, which imports none of the three."""
import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit
ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("contract", "autopilot", "simulator", "ground_station")


def _imports(package: str) -> set:
    """(file name, top-level module) of every import statement in ``package`` (relative
    imports count as the package itself)."""
    mods = set()
    for f in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                mods |= {(f.name, a.name.split(".")[0]) for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                mods.add((f.name, package if node.level else (node.module or "").split(".")[0]))
    return mods


def test_the_walk_sees_the_imports():
    """The walk itself: autopilot imports contract and ground_station imports both sides (a
    walk that found nothing would pass every rule below)."""
    assert {m for _, m in _imports("autopilot")} >= {"contract", "autopilot"}
    assert {m for _, m in _imports("ground_station")} >= {"contract", "autopilot", "simulator"}


def test_contract_imports_none_of_the_packages():
    bad = sorted((f, m) for f, m in _imports("contract") if m in ("autopilot", "simulator", "ground_station"))
    assert bad == []  # offending (file, import): none


def test_autopilot_never_imports_simulator():
    bad = sorted((f, m) for f, m in _imports("autopilot") if m in ("simulator", "ground_station"))
    assert bad == []  # number of offending files: 0


def test_simulator_never_imports_autopilot():
    bad = sorted((f, m) for f, m in _imports("simulator") if m in ("autopilot", "ground_station"))
    assert bad == []


def test_both_sides_take_the_shared_facts_from_the_contract():
    """The facts the two ends share are imported, not restated: both sides import contract."""
    for package in ("autopilot", "simulator"):
        assert "contract" in {m for _, m in _imports(package)}, package


def test_numba_cache_is_keyed_on_every_package_with_kernels():
    """contract/frames.py holds numba kernels that both sides call: its source must key the
    cache folder as the others' do (a stale kernel would survive an edit otherwise)."""
    from contract.numba_cache import NUMBA_PACKAGES, numba_source_files
    assert set(NUMBA_PACKAGES) == set(PACKAGES)
    keyed = {f.relative_to(ROOT).as_posix() for f in numba_source_files()}
    assert {"contract/frames.py", "autopilot/estimation/ekf_predict.py", "simulator/plant/dynamics.py"} <= keyed


# The layers inside the packages (ARCHITECTURE.md "Inside each package the folders show the
# layers"): pure cores import no socket, Zenoh, clock or process module; the plant imports
# nothing of the simulator process.
PURE_CORES = ("autopilot/estimation", "autopilot/control", "autopilot/formation", "autopilot/mission",
              "autopilot/protocols", "simulator/plant", "contract")
IMPURE = {"socket", "select", "selectors", "zenoh", "time", "threading", "subprocess", "multiprocessing",
          "asyncio", "signal"}


def _module_imports(folder: str) -> set:
    """(file relative to the root, full module name) of every import in ``folder``."""
    mods = set()
    for f in sorted((ROOT / folder).rglob("*.py")):
        rel = f.relative_to(ROOT).as_posix()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                mods |= {(rel, a.name) for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level:
                mods.add((rel, node.module or ""))
    return mods


def test_the_layer_walk_sees_the_imports():
    """The walk sees what the links do import (a walk that found nothing would pass below)."""
    assert ("autopilot/links/zenoh_link.py", "zenoh") in _module_imports("autopilot/links")
    assert ("simulator/process/hil_link.py", "socket") in _module_imports("simulator/process")


@pytest.mark.parametrize("folder", PURE_CORES)
def test_pure_cores_import_no_socket_zenoh_or_clock(folder):
    bad = sorted((f, m) for f, m in _module_imports(folder) if m.split(".")[0] in IMPURE)
    assert bad == []  # offending (file, import): none


@pytest.mark.parametrize("folder", PURE_CORES[:-1])
def test_pure_cores_import_no_link_or_process(folder):
    """A core never reaches up into its package's links or process mains."""
    up = ("autopilot.links", "autopilot.processes", "simulator.process")
    bad = sorted((f, m) for f, m in _module_imports(folder) if m.startswith(up))
    assert bad == []


def test_plant_imports_nothing_of_its_process():
    bad = sorted((f, m) for f, m in _module_imports("simulator/plant") if m.startswith("simulator.process"))
    assert bad == []


def test_each_package_shows_its_layers():
    """The folders ARCHITECTURE.md names exist, each with at least one module besides its
    ``__init__`` (no flat package grows back: at most the shared parameter files on top)."""
    layers = {"autopilot": {"estimation", "control", "formation", "mission", "protocols", "links", "processes"},
              "simulator": {"plant", "process"},
              "ground_station": {"client", "missions", "inprocess", "sitl", "reports", "campaign"}}
    for package, expected in layers.items():
        subs = {d.name for d in (ROOT / package).iterdir() if (d / "__init__.py").is_file()}
        assert subs == expected, package
        for sub in subs:
            assert len([f for f in (ROOT / package / sub).glob("*.py") if f.name != "__init__.py"]) >= 1
        top = sorted(f.name for f in (ROOT / package).glob("*.py") if f.name != "__init__.py")
        assert len(top) <= 2, (package, top)  # autopilot: params, nominal; ground_station: cli, scenario


def test_no_two_test_modules_share_a_name():
    """tests/ has no __init__.py: pytest imports each test module by its file name, and a second
    module of the same name in another folder stops the whole collection ("import file
    mismatch"), so every test file name is unique across tests/unit and tests/integration."""
    names = [p.name for p in (ROOT / "tests").rglob("test_*.py")]
    assert len(names) == len(set(names)), sorted(n for n in set(names) if names.count(n) > 1)
