"""The used matched stars of a night's calibrated frames, with their apparent directions.

Once the ``calibrate`` stage has run, every calibrated frame holds tens of matched reference
stars with refined pixels: the input of the focal length refined from a night (paper Sec. 3.2,
2nd mode; :mod:`.joint`). The stars' directions are *apparent* ones
(:func:`geometry.star_unit_vectors_itrs` at the frame's mid-exposure from the station):
aberration changes separations by up to ~1e-4 relative, i.e. the size of what is measured.

Inputs: ``calibrations``, ``star_matches`` and ``reference_stars`` tables (pandas) and the
stations. Output: a :class:`FrameStars` per frame. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import Station, star_unit_vectors_itrs

__all__ = ["FrameStars", "frame_star_sets"]

_R_COLS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


@dataclass(frozen=True)
class FrameStars:
    """The used matched stars of one calibrated frame.

    Attributes
    ----------
    frame_id, station : str
    t_mid : astropy.time.Time
        Mid-exposure (UTC).
    R : numpy.ndarray, shape (3, 3)
        The frame's calibrated rotation (``c = R u``).
    focal_px, xc_px, yc_px : float
        The calibration's focal length and principal point (px).
    star_id : numpy.ndarray of int64, shape (n,)
    u : numpy.ndarray, shape (n, 3)
        Apparent topocentric ITRS unit vectors of the stars at ``t_mid``.
    xy : numpy.ndarray, shape (n, 2)
        Refined pixels (``x_px``, ``y_px`` of ``star_matches``).
    """

    frame_id: str
    station: str
    t_mid: Time
    R: np.ndarray
    focal_px: float
    xc_px: float
    yc_px: float
    star_id: np.ndarray
    u: np.ndarray = field(repr=False)
    xy: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return int(self.star_id.size)


def frame_star_sets(calibrations: pd.DataFrame, matches: pd.DataFrame,
                    reference_stars: dict[str, pd.DataFrame], stations: dict[str, Station],
                    *, station: str | None = None, min_stars: int = 3) -> list[FrameStars]:
    """The used stars of every calibrated (status ``ok``) frame, with their apparent directions.

    Parameters
    ----------
    calibrations, matches : pandas.DataFrame
        The ``calibrations`` and ``star_matches`` tables of a night.
    reference_stars : dict of str to pandas.DataFrame
        ``reference_stars`` table (star_id, ra_deg, dec_deg) per region.
    stations : dict of str to geometry.Station
        Observer of each station id.
    station : str, optional
        Only this station's frames.
    min_stars : int
        Frames with fewer used stars are left out.

    Returns
    -------
    list of FrameStars
        Sorted by (station, frame_id).

    Raises
    ------
    ValueError
        A frame's region has no reference stars, a matched star is not among them, or a
        station is unknown.
    """
    cal = calibrations[calibrations["status"] == "ok"]
    if station is not None:
        cal = cal[cal["station"] == station]
    cal = cal.sort_values(["station", "frame_id"], kind="stable")
    used = matches[matches["used"].astype(bool)]
    used = used[np.isfinite(used["x_px"]) & np.isfinite(used["y_px"])]
    by_frame = {k: g.sort_values("star_id", kind="stable")
                for k, g in used.groupby(["station", "frame_id"], sort=False)}
    rows = []  # (calibration row, matches of the frame, ra, dec)
    for row in cal.itertuples(index=False):
        m = by_frame.get((row.station, row.frame_id))
        if m is None or len(m) < min_stars:
            continue
        ref = reference_stars.get(row.region)
        if ref is None:
            raise ValueError(f"frame {row.frame_id}: no reference stars for region "
                             f"{row.region!r}")
        ref = ref.set_index("star_id")
        missing = ~m["star_id"].isin(ref.index)
        if missing.any():
            raise ValueError(f"frame {row.frame_id}: matched star "
                             f"{int(m['star_id'][missing].iloc[0])} is not a reference star "
                             f"of region {row.region!r}")
        ref = ref.loc[m["star_id"].to_numpy()]
        rows.append((row, m, ref["ra_deg"].to_numpy(float), ref["dec_deg"].to_numpy(float)))
    out = []
    for st in sorted({r[0].station for r in rows}):
        if st not in stations:
            raise ValueError(f"station {st!r} of the calibrations is not in the manifest")
        mine = [r for r in rows if r[0].station == st]
        # One rigorous astropy evaluation for the whole station: one epoch per star.
        sizes = [len(r[1]) for r in mine]
        t_rows = np.repeat([pd.Timestamp(r[0].t_mid).value for r in mine], sizes)
        obstime = Time(t_rows.astype("datetime64[ns]"), scale="utc")
        u_all = star_unit_vectors_itrs(np.concatenate([r[2] for r in mine]),
                                       np.concatenate([r[3] for r in mine]), obstime,
                                       location=stations[st]).reshape(-1, 3)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        for k, (row, m, _, _) in enumerate(mine):
            R = np.array([getattr(row, c) for c in _R_COLS], float).reshape(3, 3)
            out.append(FrameStars(
                frame_id=row.frame_id, station=st,
                t_mid=Time(pd.Timestamp(row.t_mid).to_datetime64(), scale="utc"), R=R,
                focal_px=float(row.focal_px), xc_px=float(row.xc_px), yc_px=float(row.yc_px),
                star_id=m["star_id"].to_numpy(np.int64), u=u_all[starts[k]:starts[k + 1]],
                xy=m[["x_px", "y_px"]].to_numpy(float)))
    return out
