"""Imported by every dask worker of a LocalCluster when it starts: the stages and the geometry
core (with its IERS table) are loaded once, before the first unit, not inside its timing (so
is matplotlib, for the report's figures); and OpenCV keeps to one thread, since the cluster
already runs one worker per core (two workers with a thread pool each on two cores cost a
quarter of the time in contention)."""

import cv2
import matplotlib.backends.backend_agg  # noqa: F401
import matplotlib.figure  # noqa: F401

import geometry  # noqa: F401
import stages  # noqa: F401

cv2.setNumThreads(1)
