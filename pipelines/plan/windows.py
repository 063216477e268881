"""Fields and windows: when an object's track is inside both stations' fields at once.

A field is one direction on the sky (a unit vector in the tracks' TEME axes): both mounts point
at it and track the stars, so it stays put there while the object crosses it. The object is in
a station's field when its direction from that station, projected on the field's tangent plane
(gnomonic, x east, y north, turned by the camera's roll), lies within the frame less a margin.
A *window* is a run of times during which the object is in both fields and every condition of
:class:`~pipelines.plan.tracks.Conditions` holds, at least ``min_track_s`` long.

Candidate fields are put on each target's own track (its mean direction from the stations,
every ``centre_step_s``): a field centred on the track catches the object for the longest
chord the track allows through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .tracks import Conditions, Tracks, field_size_rad

__all__ = ["Candidate", "candidate_windows", "field_mask", "longest_run", "runs", "tangent_basis",
           "tangent_xy", "windows_in_field"]


def tangent_basis(centres):
    """East and north unit vectors (..., 3) at unit ``centres`` (..., 3)."""
    c = np.asarray(centres, float)
    east = np.cross(np.array([0.0, 0.0, 1.0]), c)
    norm = np.linalg.norm(east, axis=-1, keepdims=True)
    east = np.where(norm < 1e-12, np.array([0.0, 1.0, 0.0]), east / np.maximum(norm, 1e-300))
    return east, np.cross(c, east)


def tangent_xy(centre, dirs, roll_rad: float = 0.0):
    """Gnomonic coordinates (rad) of directions ``dirs`` (..., 3) about unit ``centre`` (3,),
    or about each of several centres (m, 3) giving (m, ...): "across" and "up" of an image
    whose up is at position angle ``roll_rad`` (from north through east; 0: up is north,
    across is east). NaN behind the tangent plane."""
    c = np.asarray(centre, float)
    c = c / np.linalg.norm(c, axis=-1, keepdims=True)
    east, north = tangent_basis(c)
    d = np.asarray(dirs, float)
    if c.ndim == 1:
        z, e, n = d @ c, d @ east, d @ north
    else:
        z, e, n = (np.einsum("mi,...i->m...", v, d) for v in (c, east, north))
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(z > 0, e / z, np.nan)
        y = np.where(z > 0, n / z, np.nan)
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    return x * cr - y * sr, y * cr + x * sr


def field_mask(tracks: Tracks, centre, cond: Conditions, sats=None,
               sl: slice = slice(None)) -> np.ndarray:
    """(n_sat, n_t) True where the object is inside every station's field at ``centre``
    (long side across, short side up) and every condition holds."""
    sats = np.arange(len(tracks.tles)) if sats is None else np.asarray(sats)
    ok = tracks.good[sats, sl].copy()
    roll = math.radians(cond.roll_deg)
    for k, st in enumerate(tracks.stations):
        hw, hh = field_size_rad(st, cond.edge_margin_px)
        x, y = tangent_xy(centre, tracks.direction[k, sats, sl], roll)
        with np.errstate(invalid="ignore"):
            ok &= (np.abs(x) <= hw) & (np.abs(y) <= hh)
    return ok


def runs(mask) -> list[tuple[int, int]]:
    """Runs of True in a 1-D mask, as (first, last) indices, inclusive."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def longest_run(mask) -> tuple[int, int] | None:
    """The longest run of True (the first of equals), or None."""
    found = runs(mask)
    return max(found, key=lambda r: (r[1] - r[0], -r[0])) if found else None


@dataclass(frozen=True)
class Candidate:
    """One target's window in one field: samples ``i0`` to ``i1`` of the tracks."""

    target: int
    centre: tuple[float, float, float]
    i0: int
    i1: int

    @property
    def samples(self) -> int:
        return self.i1 - self.i0


def _min_samples(tracks: Tracks, cond: Conditions) -> int:
    return int(math.ceil(cond.min_track_s / tracks.step_s - 1e-9)) if tracks.step_s else 0


def windows_in_field(tracks: Tracks, centre, cond: Conditions) -> list[Candidate]:
    """Every target's windows in a fixed field (a region given in advance)."""
    need = _min_samples(tracks, cond)
    mask = field_mask(tracks, centre, cond)
    c = tuple(float(v) for v in np.asarray(centre, float) / np.linalg.norm(centre))
    return [Candidate(s, c, a, b) for s in range(mask.shape[0]) for a, b in runs(mask[s])
            if b - a >= need]


def candidate_windows(tracks: Tracks, cond: Conditions, centre_step_s: float = 32.0
                      ) -> list[Candidate]:
    """Fields on each target's track every ``centre_step_s`` of its observable times, each
    with the target's window through it (the run of in-field times holding the centre time).
    Fields whose window is shorter than ``min_track_s`` are dropped."""
    need = _min_samples(tracks, cond)
    every = max(1, int(round(centre_step_s / tracks.step_s))) if tracks.step_s else 1
    roll = math.radians(cond.roll_deg)
    sizes = [field_size_rad(st, cond.edge_margin_px) for st in tracks.stations]
    out = []
    for s in range(len(tracks.tles)):
        for a, b in runs(tracks.good[s]):
            if b - a < need:
                continue
            tcs = np.arange(a, b + 1, every)
            mean = tracks.direction[:, s, tcs].sum(axis=0)
            centres = mean / np.linalg.norm(mean, axis=-1, keepdims=True)
            inside = np.ones((len(tcs), b + 1 - a), bool)
            for k, (hw, hh) in enumerate(sizes):
                x, y = tangent_xy(centres, tracks.direction[k, s, a:b + 1], roll)
                with np.errstate(invalid="ignore"):
                    inside &= (np.abs(x) <= hw) & (np.abs(y) <= hh)
            for j, tc in enumerate(tcs):
                hit = [r for r in runs(inside[j]) if r[0] <= tc - a <= r[1]]
                if hit and hit[0][1] - hit[0][0] >= need:
                    out.append(Candidate(s, tuple(float(v) for v in centres[j]),
                                         a + hit[0][0], a + hit[0][1]))
    return out
