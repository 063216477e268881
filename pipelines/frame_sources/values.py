"""Keyword values as numbers, angles and ids: what every keyword reader of
:mod:`pipelines.frame_sources` starts from."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from astropy import units as u
from astropy.coordinates import Angle

from schemas import validate_id

__all__ = ["keyword_number", "keyword_angle_deg", "id_keyword", "frame_id_from_name"]


def keyword_number(value) -> float | None:
    """A keyword's value as a float: a number, or a string of one (FORTRAN's 'D' exponent
    too); None for anything else (booleans included)."""
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value.strip().replace("D", "E"))
        except ValueError:
            return None
    return None


def keyword_angle_deg(value, unit_if_string, unit_if_number) -> float | None:
    """Degrees from a number (``unit_if_number``) or a sexagesimal/decimal string."""
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        x = float(value)
        return float(Angle(x, unit=unit_if_number).deg) if math.isfinite(x) else None
    if isinstance(value, str):
        text = value.strip()
        if not text:
            return None
        try:
            return float(Angle(text, unit=unit_if_string).deg)
        except (ValueError, TypeError, u.UnitsError):
            return None
    return None


def id_keyword(header: Mapping, key: str, problems: list[str]) -> str | None:
    """A keyword holding an id (FRAMEID, REGION): the valid id, or None (a bad one is a
    problem; an absent or blank one is not)."""
    value = header.get(key)
    if not isinstance(value, str) or not value.strip():
        return None
    try:
        return validate_id(value.strip(), key)
    except ValueError as exc:
        problems.append(f"{key}: {exc}")
        return None


def frame_id_from_name(path: Path) -> str:
    """A frame id from a file name: the stem with anything but letters, digits, '.', '_' and
    '-' made '-' (at most 128 characters, starting with a letter or digit)."""
    stem = path.name
    for suffix in (".fits.fz", ".fits.gz", ".fits", ".fit", ".fts", ".fz"):
        if stem.lower().endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    else:
        stem = Path(stem).stem
    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", stem).strip("-._")
    slug = re.sub(r"\.\.+", ".", slug)
    return (slug or "frame")[:128]
