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
    keyed = {(f.parent.name, f.name) for f in numba_source_files()}
    assert ("contract", "frames.py") in keyed and ("autopilot", "ekf_predict.py") in keyed
