"""Imported by every dask worker of a LocalCluster when it starts: the stages and the geometry
core (with its IERS table) are loaded once, before the first unit, not inside its timing (so
are matplotlib, for the report's figures, and the blind solver, which calibrate imports only
when a frame needs it); and OpenCV keeps to one thread, since the cluster
already runs one worker per core (two workers with a thread pool each on two cores cost a
quarter of the time in contention).

A worker also dies with its driver. The nanny is not a process of its own in a LocalCluster:
it is an object in the driver, which spawns the worker, so the worker's parent is the driver
and a SIGKILL of the driver reaches nobody else. distributed's own guard (a thread in the
worker reading a pipe from the parent) needs the GIL, which a unit in C code can hold for
seconds; so on Linux the worker asks the kernel to SIGKILL it when its parent goes
(``PR_SET_PDEATHSIG``). The kernel's "parent" is the driver's thread that spawned the worker,
distributed's per-process watcher thread, which lives until the nanny has stopped the worker.
Its temporary folder is the driver's, removed by the next run (pipelines/executors.py).
"""

import os
import signal
import sys

import cv2
import matplotlib.backends.backend_agg  # noqa: F401
import matplotlib.figure  # noqa: F401

# calibrate imports the blind solver only when a frame needs it: 0.3 s (scipy.stats) that
# every worker's first unit paid
import algorithms.astrometry.blind  # noqa: F401
import geometry  # noqa: F401
import stages  # noqa: F401

from .executors import DRIVER_PID_ENV

_PR_SET_PDEATHSIG = 1


def die_with_driver() -> bool:
    """SIGKILL this process when its parent dies (Linux); exit now if the driver is already
    gone. Returns whether the kernel will do it."""
    armed = False
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
        except (OSError, AttributeError):
            armed = False
    driver = os.environ.get(DRIVER_PID_ENV)
    if driver and os.getppid() != int(driver):  # it died before prctl: nobody will tell us
        os._exit(1)
    return armed


die_with_driver()
cv2.setNumThreads(1)
