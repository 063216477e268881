"""Imported by every dask worker of a LocalCluster when it starts: the stages and the geometry
core (with its IERS table) are loaded once, before the first unit, not inside its timing."""

import geometry  # noqa: F401
import stages  # noqa: F401
