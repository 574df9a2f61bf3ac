"""Exit status of the SITL's processes (simulator, autopilots, formation nodes), one meaning
each; ``ground_station/sitl/supervision.py`` reads them to blame the right process.
"""

EXIT_OK = 0  # the run ended as asked: duration reached, a signal, the mission's end
EXIT_INTERNAL = 1  # an internal error (a traceback in the log)
EXIT_USAGE = 2  # bad options or world file (argparse also exits 2)
EXIT_START = 3  # start failed: a port in use, no connection or no ready heartbeat in time
EXIT_LINK_LOST = 4  # a link was lost or closed (no reply within the link timeout, peer gone)
EXIT_PLANT = 5  # the plant state became non-finite


def exit_now(code: int) -> None:
    """End a SITL process with ``code`` once its outputs are closed, skipping the interpreter's
    teardown: freeing the numba/LLVM modules takes ~2 s on this 2-core machine, longer than the
    2 s a stop may take (issue 14). Under a profiler (``slung sitl --profile``) the normal exit
    runs, so that the profile is written."""
    import os
    import sys
    if sys.getprofile() is not None:
        raise SystemExit(code)
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)
