"""Three-line element-set files: a name line, then the two 69-column lines of an SGP4 set.

The writer checks the sets (:func:`geometry.orbits.parse_tles`, strict: columns, checksums,
possible elements, the catalog number the same on both lines), it does not make them.
"""

from __future__ import annotations

import pandas as pd

from geometry.orbits import parse_tles

__all__ = ["tle_text", "TLE_COLUMNS", "NAME_MAX"]

#: The table :func:`tle_text` takes (one row per element set).
TLE_COLUMNS = ("name", "tle_line1", "tle_line2")

#: The name line's width in three-line files (CelesTrak's convention).
NAME_MAX = 24


def tle_text(sets: pd.DataFrame) -> str:
    """The three-line file of ``sets`` (:data:`TLE_COLUMNS`), in table order."""
    missing = [c for c in TLE_COLUMNS if c not in sets.columns]
    if missing:
        raise ValueError(f"element sets lack the columns {missing}")
    if sets.empty:
        raise ValueError("no element sets to write")
    out = []
    for r in sets.itertuples(index=False):
        name = str(r.name)
        if not name.strip() or len(name) > NAME_MAX or "\n" in name or name[:2] in ("1 ", "2 "):
            raise ValueError(f"element set {name!r}: a name line has 1 to {NAME_MAX} "
                             "characters and does not start like an element line")
        lines = [str(r.tle_line1), str(r.tle_line2)]
        if any(len(line) != 69 for line in lines):
            raise ValueError(f"element set {name!r}: each line has 69 columns, got "
                             f"{[len(line) for line in lines]}")
        parse_tles(lines, source=f"element set {name!r}")  # raises TleError (ValueError)
        if lines[0][2:7] != lines[1][2:7]:
            raise ValueError(f"element set {name!r}: catalog numbers differ between the lines")
        out += [name, *lines]
    return "\n".join(out) + "\n"
