"""The sky regions of a night and the box their reference stars come from (Sec. 4.2).

The regions are the manifest's, else found from the frames' pointing guesses (frames linked by
a chain of pointings closer than half the field); each gets a box (the field of view plus a
margin) and an epoch (:func:`plan_regions`). Pure functions of the manifest and the frames'
headers.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from astropy import units as u
from astropy.time import Time
from scipy.spatial import cKDTree

from geometry import radec_to_unit, unit_to_radec
from schemas import FrameError, FrameHeader, NightManifest

from .config import CatalogConfig
from .query import CatalogQuery

__all__ = ["RegionPlan", "frame_headers", "plan_regions", "region_id_from_pointing",
           "regions_from_frames", "unplaced_frames"]

log = logging.getLogger("skyrange.stage.catalog")


@dataclass(frozen=True)
class RegionPlan:
    """One sky region of the night and the box its reference stars come from.

    ``source`` says where the region comes from: ``manifest``, ``frames:REGION`` (frames
    carrying the REGION keyword) or ``frames:pointing`` (frames clustered by RA/DEC guesses).
    ``width_deg``/``height_deg`` are the field of view; ``box_*`` the field plus the margin.
    """

    region: str
    source: str
    ra_deg: float
    dec_deg: float
    width_deg: float
    height_deg: float
    box_width_deg: float
    box_height_deg: float
    epoch_jyear: float | None

    def query(self, config: CatalogConfig) -> CatalogQuery:
        """The catalog query: the box widened by the crowding distance (so that a neighbour
        just outside the box still counts), every star brighter than ``mag_max``."""
        sep = config.min_separation_arcsec / 3600.0
        return CatalogQuery(self.ra_deg, self.dec_deg, width_deg=self.box_width_deg + 2 * sep,
                            height_deg=min(self.box_height_deg + 2 * sep, 180.0),
                            mag_min=None, mag_max=config.mag_max,
                            epoch_jyear=self.epoch_jyear)


def _mean_radec(ra_deg, dec_deg) -> tuple[float, float]:
    v = radec_to_unit(np.radians(np.asarray(ra_deg, float)),
                      np.radians(np.asarray(dec_deg, float))).reshape(-1, 3).sum(axis=0)
    ra, dec = unit_to_radec(v / np.linalg.norm(v))
    return float(np.degrees(ra)) % 360.0, float(np.degrees(dec))


def region_id_from_pointing(ra_deg: float, dec_deg: float) -> str:
    """A region id from a pointing: ``ra016.91n30.50`` (RA and Dec in degrees, n/s)."""
    return f"ra{ra_deg % 360.0:06.2f}{'n' if dec_deg >= 0 else 's'}{abs(dec_deg):05.2f}"


def regions_from_frames(frames: pd.DataFrame, link_deg: float) -> pd.DataFrame:
    """Sky regions from the frames' pointing guesses.

    Parameters
    ----------
    frames : pandas.DataFrame
        One row per frame: ``ra_deg``, ``dec_deg`` (the RA/DEC header guesses) and ``region``
        (the REGION keyword, or None).
    link_deg : float
        Frames without a REGION keyword pointing within this of each other (directly or
        through a chain of frames) form one region.

    Returns
    -------
    pandas.DataFrame
        One row per region, sorted by id: ``region``, ``source``, ``ra_deg``, ``dec_deg``
        (mean pointing direction), ``n_frames``, ``frame_index`` (list of row positions).
    """
    rows = []
    has_kw = frames["region"].notna().to_numpy() if len(frames) else np.zeros(0, bool)
    for region, idx in frames.loc[has_kw].groupby("region", sort=True).indices.items():
        pos = np.flatnonzero(has_kw)[idx]
        ra, dec = _mean_radec(frames["ra_deg"].to_numpy()[pos], frames["dec_deg"].to_numpy()[pos])
        rows.append({"region": str(region), "source": "frames:REGION", "ra_deg": ra,
                     "dec_deg": dec, "n_frames": len(pos), "frame_index": list(map(int, pos))})
    pointed = (np.isfinite(frames["ra_deg"].to_numpy(float))
               & np.isfinite(frames["dec_deg"].to_numpy(float))) if len(frames) else has_kw
    rest = np.flatnonzero(~has_kw & pointed)  # frames without a guess are solved blind
    if rest.size:
        u = radec_to_unit(np.radians(frames["ra_deg"].to_numpy()[rest]),
                          np.radians(frames["dec_deg"].to_numpy()[rest]))
        parent = np.arange(rest.size)

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        chord = 2.0 * math.sin(math.radians(link_deg) / 2.0)
        for i, j in cKDTree(u).query_pairs(chord, output_type="ndarray"):
            a, b = find(int(i)), find(int(j))
            if a != b:
                parent[max(a, b)] = min(a, b)
        roots = np.array([find(i) for i in range(rest.size)])
        taken = {r["region"] for r in rows}
        for root in np.unique(roots):
            pos = rest[roots == root]
            ra, dec = _mean_radec(frames["ra_deg"].to_numpy()[pos],
                                  frames["dec_deg"].to_numpy()[pos])
            rid, k = region_id_from_pointing(ra, dec), 1
            while rid in taken:
                k += 1
                rid = f"{region_id_from_pointing(ra, dec)}-{k}"
            taken.add(rid)
            rows.append({"region": rid, "source": "frames:pointing", "ra_deg": ra,
                         "dec_deg": dec, "n_frames": len(pos),
                         "frame_index": list(map(int, pos))})
    columns = ["region", "source", "ra_deg", "dec_deg", "n_frames", "frame_index"]
    out = pd.DataFrame(rows, columns=columns)
    return out.sort_values("region", kind="stable").reset_index(drop=True)


def _camera_field(manifest: NightManifest) -> tuple[float, float, float]:
    """(width, height, degrees per pixel) of the widest camera field of the night."""
    cams = [s.camera for s in manifest.stations]
    width = max(math.degrees(c.width_px / c.focal_px) for c in cams)
    height = max(math.degrees(c.height_px / c.focal_px) for c in cams)
    scale = max(math.degrees(1.0 / c.focal_px) for c in cams)
    return width, height, scale


def _jyear(t: Time) -> float:
    return float(t.tt.jyear)


def _night_epoch(night: str) -> float | None:
    """Midnight UTC after the evening ``night`` (YYYY-MM-DD), as a Julian year."""
    try:
        t = Time(f"{night}T00:00:00", format="isot", scale="utc")
    except ValueError:
        return None
    return _jyear(t + 1.0 * u.day)


def _schedule_epoch(manifest: NightManifest, region: str) -> float | None:
    entries = [e for e in manifest.schedule if e.region == region]
    if not entries:
        return None
    start = Time(min(e.start_utc for e in entries), scale="utc")
    end = Time(max(e.end_utc for e in entries), scale="utc")
    return _jyear(start + (end - start) / 2)


def _frames_table(headers: Sequence[FrameHeader], manifest: NightManifest) -> pd.DataFrame:
    return pd.DataFrame({
        "ra_deg": [h.ra_deg for h in headers], "dec_deg": [h.dec_deg for h in headers],
        "region": [manifest.region_of(h) for h in headers],
        "jyear": [_jyear(h.t_mid) for h in headers]},
        columns=["ra_deg", "dec_deg", "region", "jyear"])


def plan_regions(manifest: NightManifest, headers: Callable[[], Sequence[FrameHeader]],
                 config: CatalogConfig) -> list[RegionPlan]:
    """The regions of the night, their boxes and epochs.

    Regions are the manifest's; without any, they come from the frames' pointing guesses
    (:func:`regions_from_frames`, linking frames within half the smaller field side). The field
    of view is the manifest region's ``width_deg``/``height_deg``, else the widest camera's
    ``width_px / focal_px``; the box adds ``margin_px`` (in pixels of the finest camera) on each
    side. The epoch is the middle of the region's schedule, else the mean mid-exposure of its
    frames, else the midnight after the evening of the night. ``headers`` is called (once) only
    when frames are needed.
    """
    cam_w, cam_h, deg_per_px = _camera_field(manifest)
    margin = config.margin_px * deg_per_px
    cache: dict[str, pd.DataFrame] = {}

    def frames() -> pd.DataFrame:
        if "t" not in cache:
            cache["t"] = _frames_table(list(headers()), manifest)
        return cache["t"]

    def box(width, height):
        return width + 2 * margin, min(height + 2 * margin, 180.0)

    plans = []
    if manifest.regions:
        for r in manifest.regions:
            w = r.width_deg if r.width_deg is not None else cam_w
            h = r.height_deg if r.height_deg is not None else cam_h
            if not (w > 0 and h > 0):
                raise ValueError(f"night {manifest.night}: region {r.id} of night.toml has "
                                 f"width_deg {w} and height_deg {h}: both must be > 0")
            epoch = _schedule_epoch(manifest, r.id)
            if epoch is None:
                f = frames()
                mine = f.loc[f["region"] == r.id, "jyear"]
                epoch = float(mine.mean()) if len(mine) else _night_epoch(manifest.night)
            plans.append(RegionPlan(r.id, "manifest", float(r.ra_deg) % 360.0,
                                    float(r.dec_deg), float(w), float(h), *box(w, h), epoch))
        return plans
    f = frames()
    found = regions_from_frames(f, link_deg=min(cam_w, cam_h) / 2.0)
    for row in found.itertuples(index=False):
        epoch = float(f["jyear"].to_numpy()[row.frame_index].mean())
        plans.append(RegionPlan(row.region, row.source, row.ra_deg, row.dec_deg, cam_w, cam_h,
                                *box(cam_w, cam_h), epoch))
    return plans


def unplaced_frames(manifest: NightManifest, headers: Sequence[FrameHeader]) -> int:
    """Frames with no pointing guess that no region holds (they are solved blind)."""
    return sum(1 for h in headers if not h.has_pointing and manifest.region_of(h) is None)


def frame_headers(refs, read_header) -> list[FrameHeader]:
    out = []
    for ref in refs:
        try:
            out.append(read_header(ref))
        except FrameError as exc:
            log.warning("pointing guess of %s not used: %s", ref.path, exc)
    return out
