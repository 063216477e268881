"""The exposures of a night's schedule: one :class:`Slot` per exposure, from its schedule
entries (:func:`plan_slots`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from astropy.time import Time

from schemas import RegionSpec

__all__ = ["Slot", "plan_slots"]


@dataclass(frozen=True)
class Slot:
    region: RegionSpec
    start_utc: float  # scheduled shutter opening (POSIX UTC)
    exptime_s: float
    cadence_s: float


def _posix(iso: str) -> float:
    return float(Time(iso, scale="utc").unix)


def plan_slots(regions, schedule) -> list[Slot]:
    """Every exposure of the schedule: from start, every cadence, while it ends by the end."""
    by_id = {r.id: r for r in regions}
    slots = []
    for e in schedule:
        t0, t1 = _posix(e.start_utc), _posix(e.end_utc)
        n = int(math.floor((t1 - t0 - e.exptime_s) / e.cadence_s + 1e-9)) + 1
        slots += [Slot(by_id[e.region], t0 + k * e.cadence_s, e.exptime_s, e.cadence_s)
                  for k in range(max(n, 0))]
    return sorted(slots, key=lambda s: s.start_utc)


