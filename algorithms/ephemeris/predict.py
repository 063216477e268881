"""Every element set propagated to each stereo pair's mid-exposure (paper Sec. 7).

SGP4 is vectorised over all sets (``sgp4.SatrecArray`` through :func:`geometry.propagate_teme`);
each pair gets the ECEF position of every object near one of its fields, the ranges from both
stations, and, through each frame's calibrated camera, its pixel position in both images (the
apparent direction: light time and diurnal aberration, :func:`geometry.apparent_direction_itrs`),
with in-field flags.

A public catalog holds ~15,000 sets, most of them in low orbits. Pairs are taken in blocks of
consecutive times; all sets are propagated once at each block's middle, and only those that an
upper bound on their angular motion allows near one of the block's fields are propagated at
every pair: seconds per night, not minutes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from astropy.time import Time

from geometry import (
    Camera,
    apparent_direction_itrs,
    orbit_class,
    propagate_teme,
    teme_to_itrs_matrices,
)
from geometry.orbits import C_KM_S, EARTH_ROTATION_RAD_S, Tle
from schemas import get_artifact

__all__ = ["PairCameras", "predict_pairs"]


@dataclass
class PairCameras:
    """What a pair needs for predictions: its time and both cameras (or None)."""

    pair_id: str
    t_mid: pd.Timestamp
    cam_left: Camera | None
    cam_right: Camera | None
    pointing_left: str
    pointing_right: str


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


class _NightTimes:
    """Every time of the night (the pairs', block by block, then the blocks' middles) with
    their TEME -> ITRS matrices, evaluated once."""

    def __init__(self, blocks: list[list[PairCameras]]):
        ns = np.array([p.t_mid.value for b in blocks for p in b], dtype=np.int64)
        mids, k = [], 0
        for b in blocks:
            mids.append(ns[k] + (ns[k + len(b) - 1] - ns[k]) // 2)
            k += len(b)
        all_ns = np.concatenate([ns, np.array(mids, dtype=np.int64)])
        self.all_times = Time(all_ns.astype("datetime64[ns]"), scale="utc")
        self.n_pairs = len(ns)
        self.t_pairs = self.all_times[:len(ns)]
        self.t_mid_blocks = self.all_times[len(ns):]
        self.M, self.Mdot = teme_to_itrs_matrices(self.all_times, with_rate=True)

    def itrs(self, sel, tsel):
        """ITRS states (n_sat, n_time, 3) of satellites ``sel`` at the times ``tsel``."""
        teme = propagate_teme(sel, self.all_times[tsel])
        m, md = self.M[tsel], self.Mdot[tsel]
        r = np.einsum("tij,stj->sti", m, teme.position_km)
        v = (np.einsum("tij,stj->sti", m, teme.velocity_km_s)
             + np.einsum("tij,stj->sti", md, teme.position_km))
        return r, v


def predict_pairs(tles: list[Tle], pairs: list[PairCameras], o_l, o_r, *,
                  margin_px: float = 150.0, block_pairs: int = 24) -> pd.DataFrame:
    """Rows of the ``predictions`` artifact for ``pairs`` (see the module docstring)."""
    cols = get_artifact("predictions").schema.names
    if not tles or not pairs:
        return pd.DataFrame(columns=cols)
    o_l, o_r = np.asarray(o_l, float), np.asarray(o_r, float)
    sets = {"name": np.array([t.name.strip() or str(t.satnum) for t in tles], dtype=object),
            "object_id": np.array([str(t.satnum) for t in tles], dtype=object),
            "orbit_class": np.array([orbit_class(t) for t in tles], dtype=object)}
    sats = [t.satrec() for t in tles]
    order = sorted(range(len(pairs)), key=lambda k: pairs[k].t_mid)
    block_pairs = max(block_pairs, 1)
    blocks = [[pairs[k] for k in order[b0:b0 + block_pairs]]
              for b0 in range(0, len(order), block_pairs)]
    night = _NightTimes(blocks)
    out = []
    first = 0
    for bi, block in enumerate(blocks):
        tsel = np.arange(first, first + len(block))
        first += len(block)
        idx = _near_a_field(night, sats, bi, tsel, block, o_l, margin_px)
        if not len(idx):
            continue
        fine_r, fine_v = night.itrs([sats[k] for k in idx], tsel)
        for ti, p in enumerate(block):
            rows = _pair_rows(p, fine_r[:, ti], fine_v[:, ti], idx, sets, o_l, o_r, margin_px)
            if rows is not None:
                out.append(rows)
    if not out:
        return pd.DataFrame(columns=cols)
    # one table from the pairs' columns (a DataFrame per pair cost 4 ms each)
    table = pd.DataFrame({c: np.concatenate([o[c] for o in out]) for c in out[0]})
    table["t_mid"] = pd.to_datetime(table["t_mid"], unit="ns", utc=True)
    return table[cols]


def _near_a_field(night: _NightTimes, sats, bi: int, tsel, block: list[PairCameras], o_l,
                  margin_px: float) -> np.ndarray:
    """The prefilter of block ``bi``: the satellites that an upper bound on their angular
    motion over the block allows near one of its fields (indexes into ``sats``)."""
    cams = [(p, c) for p in block for c in (p.cam_left, p.cam_right) if c is not None]
    if not cams:
        return np.zeros(0, dtype=np.intp)
    times = night.t_pairs[tsel]
    t_c = night.t_mid_blocks[bi]
    half_span = float(max(abs((times - t_c).sec))) + 1.0
    r_c, v_c = night.itrs(sats, np.array([night.n_pairs + bi]))
    X, V = r_c[:, 0], v_c[:, 0]
    L = X - o_l
    rng = np.linalg.norm(L, axis=-1)
    speed = np.linalg.norm(V, axis=-1)
    near = rng - speed * half_span
    with np.errstate(divide="ignore", invalid="ignore"):
        omega = np.where(near > 100.0, 1.5 * speed / near, np.inf) + EARTH_ROTATION_RAD_S
    u = _unit(L)
    keep = np.zeros(len(sats), bool)
    for _, cam in cams:
        radius = np.hypot(cam.width, cam.height) / 2.0 + margin_px + 50.0
        radius_rad = radius / cam.focal_px
        ang = np.arccos(np.clip(u @ cam.boresight, -1.0, 1.0))
        keep |= np.isfinite(rng) & (ang <= radius_rad + omega * half_span)
    return np.flatnonzero(keep)


def _pair_rows(p: PairCameras, Xk, Vk, idx, sets: dict, o_l, o_r,
               margin_px: float) -> dict | None:
    """One pair's prediction columns, for the prefiltered satellites ``idx`` at ITRS states
    ``Xk``, ``Vk``; None when none is within ``margin_px`` of either frame."""
    good = np.isfinite(Xk[:, 0])
    if not good.any():
        return None
    Xk, Vk, kk = Xk[good], Vk[good], idx[good]
    lt = np.linalg.norm(Xk - o_l, axis=-1) / C_KM_S
    X_lt = Xk - Vk * lt[:, None]
    pix = {}
    for side, cam, o in (("left", p.cam_left, o_l), ("right", p.cam_right, o_r)):
        if cam is None:
            nan = np.full(len(kk), np.nan)
            pix[side] = (nan, nan, np.zeros(len(kk), bool), np.zeros(len(kk), bool))
            continue
        d = apparent_direction_itrs(Xk, Vk, o)
        x, y, _ = cam.project(d)
        pix[side] = (x, y, cam.in_image(x, y), cam.in_image(x, y, margin=-margin_px))
    s = pix["left"][3] | pix["right"][3]
    if not s.any():
        return None
    n = int(s.sum())
    return {
        "pair_id": np.full(n, p.pair_id, dtype=object),
        "t_mid": np.full(n, p.t_mid.value, dtype=np.int64),
        "object_id": sets["object_id"][kk[s]],
        "name": sets["name"][kk[s]], "orbit_class": sets["orbit_class"][kk[s]],
        "x_ecef_km": Xk[s, 0], "y_ecef_km": Xk[s, 1], "z_ecef_km": Xk[s, 2],
        "x_ecef_lt_km": X_lt[s, 0], "y_ecef_lt_km": X_lt[s, 1],
        "z_ecef_lt_km": X_lt[s, 2],
        "range_left_km": np.linalg.norm(Xk[s] - o_l, axis=-1),
        "range_right_km": np.linalg.norm(Xk[s] - o_r, axis=-1),
        "range_left_lt_km": np.linalg.norm(X_lt[s] - o_l, axis=-1),
        "x_left_px": pix["left"][0][s], "y_left_px": pix["left"][1][s],
        "x_right_px": pix["right"][0][s], "y_right_px": pix["right"][1][s],
        "in_left": pix["left"][2][s], "in_right": pix["right"][2][s],
        "pointing_left": np.full(n, p.pointing_left, dtype=object),
        "pointing_right": np.full(n, p.pointing_right, dtype=object)}
