"""Flight software: estimator, control chain, allocation, formation control, L1 layer.

Never imports ``simulator``: flight software cannot see the truth.
"""

import hashlib as _hashlib
import os as _os
import pathlib as _pathlib


NUMBA_PACKAGES = ("autopilot", "simulator", "ground_station")  # the packages whose sources key the cache


def numba_source_files() -> list:
    """The source files of NUMBA_PACKAGES, in a fixed order (what the cache folder is keyed on)."""
    root = _pathlib.Path(__file__).resolve().parent.parent
    return [f for name in NUMBA_PACKAGES for f in sorted((root / name).glob("*.py"))]


def _numba_cache_dir() -> str:
    """A numba cache folder keyed by the sources of both numeric packages.

    numba's on-disk cache checks only the file of the function it compiled, not the functions
    it calls from other modules, so an edit to a core would leave stale machine code behind.
    Keying the folder on a hash of the sources of the three packages (``ground_station`` has
    kernels that call the others) makes any edit start from a fresh cache. (The same few lines
    sit in both numeric packages' ``__init__``: neither may import the other.)
    """
    h = _hashlib.sha1()
    for f in numba_source_files():
        h.update(f.name.encode() + f.read_bytes())
    base = _pathlib.Path(_os.environ.get("XDG_CACHE_HOME", _pathlib.Path.home() / ".cache"))
    return str(base / "slung" / "numba" / h.hexdigest()[:16])


_os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())
