"""Which element sets a plan is for: ``--targets`` as orbit classes, families or catalog
numbers.

A target is one of: an orbit class of the predict stage (``MEO``, ``HEO``, ``GEO``, ``LEO``,
:func:`stages.predict.orbit_class`); a family, ``GNSS`` (the navigation constellations, by
the names the public catalogs give them); a catalog number (``24876``); or any other word,
matched in the object's name (``MOLNIYA``, ``"NAVSTAR 38"``), case-insensitive. No target:
every element set of the file. The file may be any element-set file: the night's, a public
catalog's, or element sets fitted to the night's own detections.
"""

from __future__ import annotations

from geometry.orbits import Tle
from stages.predict import orbit_class

__all__ = ["GNSS_NAMES", "ORBIT_CLASSES", "select_targets"]

ORBIT_CLASSES = ("MEO", "HEO", "GEO", "LEO")
#: Words in the names public catalogs give navigation satellites (GPS: "NAVSTAR 38 (USA
#: 126)", "OPS 5111 (NAVSTAR 1)"; GLONASS: "COSMOS 2457 (GLONASS)"; Galileo "GSAT0101
#: (GALILEO-PFM)"; BeiDou "BEIDOU 3"; QZSS "QZS-1"; IRNSS/NavIC).
GNSS_NAMES = ("NAVSTAR", "GPS ", "GLONASS", "GALILEO", "BEIDOU", "COMPASS", "QZS", "IRNSS")


def _matches(tle: Tle, target: str) -> bool:
    word = target.strip().upper()
    name = tle.name.upper()
    if word in ORBIT_CLASSES:
        return orbit_class(tle) == word
    if word == "GNSS":
        return any(k in name for k in GNSS_NAMES)
    if word.isdigit():
        return tle.satnum == int(word)
    return word in name


def select_targets(tles: list[Tle], targets: list[str] | None) -> list[Tle]:
    """The element sets matching any of ``targets`` (all of them for none), in file order,
    one per catalog number (the first).

    Raises
    ------
    ValueError
        A target that matches nothing (it names what it looked for).
    """
    seen: set[int] = set()
    unique = []
    for t in tles:
        if t.satnum not in seen:
            seen.add(t.satnum)
            unique.append(t)
    if not targets:
        return unique
    lost = [w for w in targets if not any(_matches(t, w) for t in unique)]
    if lost:
        raise ValueError(f"no element set matches target{'s' * (len(lost) > 1)} "
                         f"{', '.join(repr(w) for w in lost)} (a target is an orbit class "
                         f"{'/'.join(ORBIT_CLASSES)}, GNSS, a catalog number or a word of "
                         "the object's name)")
    return [t for t in unique if any(_matches(t, w) for w in targets)]
