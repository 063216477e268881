"""Sensor keywords: the Bayer mosaic, the black level and the saturation level (ADU).

BLKLEVEL, else minus PEDESTAL (MaxIm adds it to get zero-based ADU); SATURATE; a camera raw's
LibRaw pattern, black and white levels; else the station file's camera. OFFSET is a camera
setting in its own units, not ADU: not used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from schemas import CameraSpec
from schemas.frames import BAYER_PATTERNS

from .values import keyword_number

__all__ = ["bayer_keywords", "sensor_levels"]


def bayer_keywords(header: Mapping, problems: list[str]) -> tuple[str | None, str | None]:
    """The colour mosaic and its keyword: BAYERPAT, COLORTYP, a FILTER that is a mosaic,
    shifted by XBAYROFF/YBAYROFF (BAYOFFX/BAYOFFY); (None, None): a monochrome sensor."""
    g = header.get
    for key in ("BAYERPAT", "COLORTYP", "FILTER"):
        value = g(key)
        if not isinstance(value, str):
            if key == "BAYERPAT" and value is not None:
                problems.append(f"BAYERPAT {value!r} is not one of {', '.join(BAYER_PATTERNS)}")
                return None, key
            continue
        pattern = value.strip().upper()
        if pattern in BAYER_PATTERNS:
            break
        if key == "BAYERPAT" and pattern not in ("", "NONE", "MONO"):
            problems.append(f"BAYERPAT {value!r} is not one of {', '.join(BAYER_PATTERNS)}")
            return None, key
    else:
        return None, None
    dx = int(keyword_number(g("XBAYROFF", g("BAYOFFX", 0))) or 0) % 2
    dy = int(keyword_number(g("YBAYROFF", g("BAYOFFY", 0))) or 0) % 2
    if dx or dy:
        cells = [[pattern[0], pattern[1]], [pattern[2], pattern[3]]]
        pattern = "".join(cells[(r + dy) % 2][(c + dx) % 2] for r in (0, 1) for c in (0, 1))
    return pattern, key


def sensor_levels(header: Mapping, camera: Mapping | None, cam: CameraSpec | None,
                  problems: list[str], notes: list[str]
                  ) -> tuple[str | None, float | None, float | None]:
    """(Bayer pattern, black level, saturation level) of the frame: its keywords' (a camera
    file's: LibRaw's), else the station file's camera ``cam``; levels out of range are
    problems."""
    g = header.get
    if camera is not None:
        bayer = camera.get("bayer_pattern")
        black = camera.get("black_level_adu")
        saturate = camera.get("white_level_adu")
    else:
        bayer, _ = bayer_keywords(header, problems)
        black = keyword_number(g("BLKLEVEL"))
        if black is None and keyword_number(g("PEDESTAL")) is not None:
            black = -keyword_number(g("PEDESTAL"))
            notes.append(f"black level {black:g} ADU from PEDESTAL")
        saturate = keyword_number(g("SATURATE"))
    if cam is not None:
        bayer = bayer or cam.bayer_pattern
        black = black if black is not None else cam.black_level_adu
        saturate = saturate if saturate is not None else cam.saturation_adu
    if black is not None and not (math.isfinite(black) and black >= 0):
        problems.append(f"black level {black!r} ADU must be >= 0")
        black = None
    if saturate is not None and not (math.isfinite(saturate) and saturate > (black or 0.0)):
        problems.append(f"saturation {saturate!r} ADU must be above the black level")
        saturate = None
    return bayer, black, saturate
