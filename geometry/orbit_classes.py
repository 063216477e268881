"""The orbit class of an element set (MEO, HEO, GEO, LEO): one rule for the simulator's truth
and the predict stage's predictions, so that a truth object and its prediction agree.

From the mean motion n (rev/day, line 2 columns 53-63) and the eccentricity e (columns 27-33),
in this order:

- HEO, highly elliptical: e > 0.25 (Molniya orbits e ~0.7, transfer orbits ~0.7). The boundary
  usual for calling an orbit near-circular; below it the period decides. Of the paper night's
  232 real sets only MOLNIYA 1-44 (e 0.40, 7.6 rev/day, a decaying Molniya) lies between 0.25
  and 0.5; every other Molniya there has e > 0.5, every GLONASS and NAVSTAR e < 0.03.
- GEO, geosynchronous: 0.9 < n < 1.1 (a period within ~10 % of the sidereal day,
  1.0027 rev/day).
- LEO: n > 6 (a period under 4 h, a circular altitude under ~7,800 km). The common LEO limit
  is lower, 2,000 km (~11.25 rev/day): objects between the two are LEO here.
- MEO: the rest (GNSS, ~2 rev/day).
"""

from __future__ import annotations

from geometry.orbits import Tle

__all__ = ["HEO_MIN_ECCENTRICITY", "orbit_class"]

HEO_MIN_ECCENTRICITY = 0.25
GEO_MEAN_MOTION_REV_DAY = (0.9, 1.1)
LEO_MIN_MEAN_MOTION_REV_DAY = 6.0


def orbit_class(tle: Tle) -> str:
    """"HEO", "GEO", "LEO" or "MEO" of ``tle`` (the rules in the module docstring)."""
    n = float(tle.line2[52:63])
    e = float("0." + tle.line2[26:33].strip())
    if e > HEO_MIN_ECCENTRICITY:
        return "HEO"
    if GEO_MEAN_MOTION_REV_DAY[0] < n < GEO_MEAN_MOTION_REV_DAY[1]:
        return "GEO"
    if n > LEO_MIN_MEAN_MOTION_REV_DAY:
        return "LEO"
    return "MEO"
