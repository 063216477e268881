"""Choosing the night's visits: which field when, to catch as many targets as possible for as
long as possible, with the mount's slew and settle times between fields.

A visit is a field and an interval of the tracks' samples; it *catches* every target that is
in both fields, with every condition met, for at least ``min_track_s`` inside it (not only the
target it was chosen for: two GLONASS of one plane cross one field minutes apart, as in the
paper's field SAO37985). Between two visits of different fields the mount needs
``angle / slew_deg_s + settle_s``; staying in a field costs nothing.

Three strategies, each a greedy rule, are run and the best plan is kept (most targets, then
most target-seconds); every strategy's score is kept with the plan so the choice can be
checked:

- ``earliest-end``: in time order, the feasible window that ends first (the rule that is
  optimal for interval scheduling without slews), or staying in the current field for a
  target that comes through it;
- ``longest-first``: the longest windows first, each put in the timeline where its slews to
  the visits before and after it fit (trimmed if need be);
- ``fewest-options``: the targets with the fewest windows first, each with its longest window
  that fits.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .tracks import Conditions, Tracks
from .windows import Candidate, field_mask, longest_run, runs

__all__ = ["STRATEGIES", "Schedule", "Visit", "best_schedule", "catches", "slew_time_s"]

STRATEGIES = ("earliest-end", "longest-first", "fewest-options")


@dataclass
class Visit:
    """A field (unit vector, tracks' TEME axes) observed from sample ``i0`` to ``i1``."""

    centre: np.ndarray
    i0: int
    i1: int
    target: int
    caught: dict[int, tuple[int, int]] = field(default_factory=dict)


@dataclass
class Schedule:
    strategy: str
    visits: list[Visit]
    step_s: float

    @property
    def targets(self) -> set[int]:
        return {t for v in self.visits for t in v.caught}

    @property
    def observed_s(self) -> float:
        return self.step_s * sum(b - a for v in self.visits for a, b in v.caught.values())

    @property
    def score(self) -> tuple[int, float]:
        return len(self.targets), self.observed_s


def slew_time_s(a, b, cond: Conditions) -> float:
    """Time from the end of a visit of field ``a`` to the start of one of field ``b``."""
    ang = math.degrees(math.acos(float(np.clip(np.dot(a, b), -1.0, 1.0))))
    return 0.0 if ang < 1e-6 else ang / cond.slew_deg_s + cond.settle_s


def _samples(seconds: float, step: float) -> int:
    return int(math.ceil(seconds / step - 1e-9))


def catches(tracks: Tracks, centre, i0: int, i1: int, cond: Conditions
            ) -> dict[int, tuple[int, int]]:
    """Every target in the field at ``centre`` for ``min_track_s`` within samples i0..i1:
    target -> (first, last) sample of its longest run there."""
    need = _samples(cond.min_track_s, tracks.step_s)
    mask = field_mask(tracks, centre, cond, sl=slice(i0, i1 + 1))
    out = {}
    for s in np.flatnonzero(mask.sum(axis=1) > need):
        r = longest_run(mask[s])
        if r is not None and r[1] - r[0] >= need:
            out[int(s)] = (i0 + r[0], i0 + r[1])
    return out


class _Fields:
    """Candidates as arrays, the richness test cached per field."""

    def __init__(self, tracks: Tracks, cands: list[Candidate], cond: Conditions,
                 rich: Callable[[np.ndarray], bool]):
        self.tracks, self.cond, self.rich_fn = tracks, cond, rich
        self.tgt = np.array([c.target for c in cands], int)
        self.i0 = np.array([c.i0 for c in cands], int)
        self.i1 = np.array([c.i1 for c in cands], int)
        self.centre = np.array([c.centre for c in cands], float).reshape(-1, 3)
        self.step = tracks.step_s
        self.need = _samples(cond.min_track_s, self.step)
        self.max_n = int(cond.max_visit_s // self.step)
        self._rich: dict[tuple, bool] = {}

    def rich(self, centre) -> bool:
        key = tuple(np.round(centre, 9))
        if key not in self._rich:
            self._rich[key] = bool(self.rich_fn(np.asarray(centre)))
        return self._rich[key]

    def slew_samples(self, prev, centres) -> np.ndarray:
        ang = np.degrees(np.arccos(np.clip(centres @ prev, -1.0, 1.0)))
        sec = np.where(ang < 1e-6, 0.0, ang / self.cond.slew_deg_s + self.cond.settle_s)
        return np.ceil(sec / self.step - 1e-9).astype(int)

    def visit(self, centre, s: int, e: int, target: int) -> Visit:
        return Visit(np.asarray(centre, float), s, e, target,
                     catches(self.tracks, centre, s, e, self.cond))


def _stay(f: _Fields, prev: Visit, caught: set[int]) -> tuple[int, int, int] | None:
    """The earliest-ending window of an uncaught target in the current field after it."""
    start = prev.i1
    mask = field_mask(f.tracks, prev.centre, f.cond, sl=slice(start, None))
    best = None
    for s in range(mask.shape[0]):
        if s in caught or not mask[s].any():
            continue
        for a, b in runs(mask[s]):
            a, b = start + a, min(start + b, start + a + f.max_n)
            if b - a >= f.need and (best is None or b < best[1]):
                best = (a, b, s)
                break
    return best


def _earliest_end(f: _Fields) -> list[Visit]:
    visits: list[Visit] = []
    caught: set[int] = set()
    alive = np.ones(len(f.tgt), bool)
    while True:
        prev = visits[-1] if visits else None
        open_ = alive & ~np.isin(f.tgt, list(caught))
        s = f.i0.copy() if prev is None else np.maximum(
            f.i0, prev.i1 + f.slew_samples(prev.centre, f.centre))
        e = np.minimum(f.i1, s + f.max_n)
        feas = np.flatnonzero(open_ & (e - s >= f.need))
        stay = _stay(f, prev, caught) if prev is not None else None
        if not len(feas) and stay is None:
            return visits
        k = feas[np.lexsort((-(e[feas] - s[feas]), e[feas]))[0]] if len(feas) else None
        if stay is not None and (k is None or stay[1] <= e[k]):
            visits.append(f.visit(prev.centre, stay[0], stay[1], stay[2]))
        elif not f.rich(f.centre[k]):
            alive[k] = False
            continue
        else:
            visits.append(f.visit(f.centre[k], int(s[k]), int(e[k]), int(f.tgt[k])))
        caught |= set(visits[-1].caught)


def _insert(f: _Fields, order, one_per_target: bool) -> list[Visit]:
    visits: list[Visit] = []
    caught: set[int] = set()
    tried: set[int] = set()
    for k in order:
        t = int(f.tgt[k])
        if t in caught or (one_per_target and t in tried):
            continue
        s, e = int(f.i0[k]), int(min(f.i1[k], f.i0[k] + f.max_n))
        pos = sum(1 for v in visits if v.i0 < s)
        if pos > 0:
            p = visits[pos - 1]
            s = max(s, p.i1 + int(f.slew_samples(p.centre, f.centre[k:k + 1])[0]))
        if pos < len(visits):
            n = visits[pos]
            e = min(e, n.i0 - int(f.slew_samples(n.centre, f.centre[k:k + 1])[0]))
        if e - s < f.need or not f.rich(f.centre[k]):
            continue
        tried.add(t)
        v = f.visit(f.centre[k], s, e, t)
        visits.insert(pos, v)
        caught |= set(v.caught)
    return visits


def _plan(f: _Fields, strategy: str) -> list[Visit]:
    dur = f.i1 - f.i0
    if strategy == "earliest-end":
        return _earliest_end(f)
    if strategy == "longest-first":
        return _insert(f, np.lexsort((f.i0, -dur)), one_per_target=False)
    if strategy == "fewest-options":
        counts = np.bincount(f.tgt, minlength=int(f.tgt.max()) + 1)[f.tgt]
        return _insert(f, np.lexsort((f.i0, -dur, f.tgt, counts)), one_per_target=False)
    raise ValueError(f"unknown strategy {strategy!r}; known: {', '.join(STRATEGIES)}")


def best_schedule(tracks: Tracks, cands: list[Candidate], cond: Conditions,
                  rich: Callable[[np.ndarray], bool], strategies=STRATEGIES
                  ) -> tuple[Schedule, list[Schedule]]:
    """The best of ``strategies``' schedules (most targets, then most target-seconds; the
    first of equals), and all of them. ``rich(centre)`` says whether a field has enough
    catalog stars to calibrate on (a poor field is never visited)."""
    if not cands:
        empty = [Schedule(s, [], tracks.step_s) for s in strategies]
        return empty[0], empty
    f = _Fields(tracks, cands, cond, rich)
    found = [Schedule(s, _plan(f, s), tracks.step_s) for s in strategies]
    best = max(found, key=lambda sch: sch.score)  # max keeps the first of equals
    return best, found
