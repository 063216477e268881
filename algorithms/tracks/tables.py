"""A night's tracks: every region linked (:func:`.link.link_region`), numbered, tabled.

Tracks are numbered "T0001".. by start time (then region and first detection). A track is
``correlated`` with a catalog object when that object's identification is the most common
among its detections and covers at least half of them; its ``object_id`` is then that
object's catalog number. An uncorrelated track of at least
:attr:`~.TracksConfig.min_detections` gets a number of its own, from
:attr:`~.TracksConfig.first_uncorrelated` up by start time, skipping every number of the
night's element sets (as stvid numbers its unknowns); a shorter one has status "short" and no
number.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pandas as pd

from schemas import get_artifact

from .config import TracksConfig
from .link import link_region

__all__ = ["build_tracks"]


def _empty(artifact: str) -> pd.DataFrame:
    return pd.DataFrame(columns=get_artifact(artifact).schema.names)


def _region_pairs(pairs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    paired = pairs[pairs.status == "paired"].sort_values(["t_mid", "pair_id"], kind="stable")
    return {str(r): g.reset_index(drop=True) for r, g in paired.groupby("region", sort=True)}


def _label_night(det: pd.DataFrame, pairs: pd.DataFrame, p: TracksConfig) -> pd.Series:
    """Per detection row, (region, label) of its track; NaN where its pair is unknown."""
    t0 = det.t_obs.min()
    t_s = (det.t_obs - t0).dt.total_seconds().to_numpy()
    out = pd.Series([None] * len(det), index=det.index, dtype=object)
    for region, rp in _region_pairs(pairs).items():
        index = dict(zip(rp.pair_id, range(len(rp)), strict=True))
        sel = det.pair_id.map(index).notna().to_numpy()
        if not sel.any():
            continue
        sub = det[sel]
        pair_t = (rp.t_mid - t0).dt.total_seconds().to_numpy()
        labels = link_region(sub, t_s[sel], sub.pair_id.map(index).to_numpy(int), pair_t, p)
        out[sub.index] = [(region, int(k)) for k in labels]
    return out


def _correlation(ids: pd.Series) -> str | None:
    """The catalog object most of the track's detections are identified as (at least half of
    them), or None."""
    named = [i for i in ids if isinstance(i, str)]
    if not named:
        return None
    best, count = Counter(sorted(named)).most_common(1)[0]
    return best if 2 * count >= len(ids) else None


def _numbers(catalog_numbers, first: int):
    """Own catalog numbers from ``first`` up, skipping those of the element sets."""
    taken = {int(n) for n in catalog_numbers}
    n = first
    while True:
        if n not in taken:
            yield n
        n += 1


def build_tracks(detections: pd.DataFrame, pairs: pd.DataFrame, catalog_numbers=(),
                 config: TracksConfig | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The ``tracks`` and ``track_detections`` tables of a night.

    ``detections`` is the ``detections`` table (with ``t_obs`` and the directions),
    ``pairs`` the ``pairs`` table (region and time of every pair: the pairs without a
    detection count as missed), ``catalog_numbers`` those of the night's element sets.
    """
    p = config or TracksConfig()
    if detections is None or not len(detections):
        return _empty("tracks"), _empty("track_detections")
    det = detections.sort_values(["t_obs", "pair_id", "x_left", "y_left"],
                                 kind="stable").reset_index(drop=True)
    key = _label_night(det, pairs, p)
    det = det[key.notna()].assign(key=key[key.notna()])
    groups = [g for _, g in det.groupby("key", sort=False)]
    groups.sort(key=lambda g: (g.t_obs.iloc[0], g.key.iloc[0][0], g.pair_id.iloc[0],
                               g.x_left.iloc[0], g.y_left.iloc[0]))
    numbers = _numbers(catalog_numbers, p.first_uncorrelated)
    rows, members = [], []
    for n, g in enumerate(groups, start=1):
        track_id = f"T{n:04d}"
        obj = _correlation(g.object_id)
        ok = len(g) >= p.min_detections
        own = str(next(numbers)) if obj is None and ok else obj
        rows.append({"track_id": track_id, "object_id": own, "correlated": obj is not None,
                     "region": g.key.iloc[0][0], "n_detections": len(g),
                     "t_start": g.t_obs.min(), "t_end": g.t_obs.max(),
                     "status": "ok" if ok else "short",
                     "reason": None if ok else
                     f"{len(g)} detection(s), fewer than {p.min_detections}"})
        members.append(pd.DataFrame({
            "track_id": track_id, "pair_id": g.pair_id.to_numpy(),
            "x_left": g.x_left.to_numpy(float), "y_left": g.y_left.to_numpy(float),
            "t_obs": g.t_obs.to_numpy(), "object_id": g.object_id.to_numpy(object)}))
    tracks = pd.DataFrame(rows)
    tracks["n_detections"] = tracks.n_detections.astype(np.int32)
    return tracks, pd.concat(members, ignore_index=True)
