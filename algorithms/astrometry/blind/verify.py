"""Checking a blind solve's candidate pointings against one frame's sources: the quick
screen of a 4-star rotation, then the refinement on every matched star and the false-alarm
test (see the package docstring)."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import chain

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import binom

from .index import PatternIndex
from .solution import BlindSolution, rotation_pointing
from .sphere import chord, normalize


def camera_rays(xy: np.ndarray, f, xc: float, yc: float) -> np.ndarray:
    """Unit camera rays (..., 3) of pixels (..., 2) for focal length(s) ``f`` (scalar or
    one per leading row)."""
    f = np.asarray(f, float)[..., None] if np.ndim(f) else f
    v = np.stack([(xy[..., 0] - xc) / f, (xy[..., 1] - yc) / f, np.ones(xy.shape[:-1])],
                 axis=-1)
    return normalize(v)


def _kabsch(S: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Orthogonal R (det +1 or -1, whichever fits) with ``C_i ~ R S_i``: (K, n, 3) ->
    (K, 3, 3). The parity is free: a mirrored frame gives det -1."""
    U, _, Vt = np.linalg.svd(np.einsum("kni,knj->kij", C, S))
    return U @ Vt


@dataclass
class Frame:
    """One frame's sources and the verification settings of :func:`solve_blind`."""

    xy: np.ndarray  # (N, 2) finite sources
    rows: np.ndarray  # their rows in the caller's array
    width: int
    height: int
    index: PatternIndex
    match_px: float
    min_matches: int
    false_alarm: float

    def __post_init__(self):
        self.tree = cKDTree(self.xy)
        self.xc, self.yc = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        self.half_diag = 0.5 * np.hypot(self.width, self.height)
        # a rotation from 4 stars is good to a few px at the frame's corners
        self.first_radius = max(4.0 * self.match_px, 0.01 * self.half_diag)
        self.p_chance = min(1.0, len(self.xy) * np.pi * self.match_px**2
                            / (self.width * self.height))
        self.n_tried = 0

    def stars_in_view(self, R: np.ndarray, f) -> list:
        """Index stars within the frame's half-diagonal of each camera's axis (R[..., 2])."""
        radius = chord(min(np.arctan(1.05 * self.half_diag / np.min(f)), np.pi / 2))
        return self.index.star_tree.query_ball_point(R[..., 2, :], radius)

    def project(self, R, S, f):
        c = S @ R.T
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.stack([self.xc + f * c[:, 0] / c[:, 2], self.yc + f * c[:, 1] / c[:, 2]],
                          axis=-1)
        xy[c[:, 2] <= 0] = np.nan
        return xy

    def inside(self, xy):
        return ((xy[..., 0] >= -0.5) & (xy[..., 0] < self.width - 0.5)
                & (xy[..., 1] >= -0.5) & (xy[..., 1] < self.height - 0.5))

    def fit(self, S, xy, f, iterations: int = 3):
        """Rotation and focal length of stars ``S`` (n, 3) seen at pixels ``xy`` (n, 2):
        Wahba's problem on the rays, then the least-squares scale, in turn."""
        d = xy - np.array([self.xc, self.yc])
        for _ in range(iterations):
            R = _kabsch(S[None], camera_rays(xy, f, self.xc, self.yc)[None])[0]
            c = S @ R.T
            X = c[:, :2] / c[:, 2:3]
            f = float((X * d).sum() / (X * X).sum())
        return R, f

    def match(self, pred, radius):
        """One-to-one matches of predicted pixels to sources within ``radius``: (pred,
        source) rows."""
        d, j = self.tree.query(np.nan_to_num(pred, nan=-1e9), distance_upper_bound=radius)
        ok = np.isfinite(d)
        i, j, d = np.flatnonzero(ok), j[ok], d[ok]
        o = np.lexsort((d, j))  # per source, the closest prediction first
        i, j = i[o], j[o]
        first = np.r_[True, j[1:] != j[:-1]]
        return i[first], j[first]

    def screen(self, src, stars, f):
        """Candidates (rows of ``src`` (K, 4) sources matched to index ``stars`` (K, 4) at
        focal lengths ``f`` (K,)) whose 4-star rotation puts at least ``min_matches`` index
        stars on sources within ``first_radius``, most first."""
        V = self.index.star_vectors
        S = V[stars]
        C = camera_rays(self.xy[src], f, self.xc, self.yc)
        R = _kabsch(S, C)
        resid = np.linalg.norm(np.einsum("kij,knj->kni", R, S) - C, axis=2).max(axis=1)
        ab_px = np.linalg.norm(self.xy[src[:, 0]] - self.xy[src[:, 1]], axis=1)
        k = np.flatnonzero(resid * f <= self.index.code_tol * ab_px + 2 * self.match_px)
        self.n_tried += len(src) - len(k)
        if len(k) == 0:
            return k
        lists = self.stars_in_view(R[k], f[k])
        lens = np.fromiter(map(len, lists), np.int64, len(lists))
        flat = np.fromiter(chain.from_iterable(lists), np.int64, int(lens.sum()))
        owner = np.repeat(np.arange(len(k)), lens)
        c = np.einsum("nij,nj->ni", R[k][owner], V[flat])
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.stack([self.xc + f[k][owner] * c[:, 0] / c[:, 2],
                           self.yc + f[k][owner] * c[:, 1] / c[:, 2]], axis=-1)
        seen = (c[:, 2] > 0) & self.inside(xy)
        d, _ = self.tree.query(xy[seen], distance_upper_bound=self.first_radius)
        hits = np.bincount(owner[seen][np.isfinite(d)], minlength=len(k))
        best = np.flatnonzero(hits >= self.min_matches)
        self.n_tried += len(k) - len(best)
        return k[best[np.argsort(-hits[best], kind="stable")]]

    def accept(self, src, stars, f) -> BlindSolution | None:
        """Refine one candidate on every star it matches, in shrinking radii; the solution
        if its matches are beyond chance."""
        self.n_tried += 1
        V = self.index.star_vectors
        R, f = self.fit(V[stars], self.xy[src], f)
        for radius in (self.first_radius, 2 * self.match_px, self.match_px, None):
            near = np.asarray(self.stars_in_view(R, f), np.int64)
            pred = self.project(R, V[near], f)
            seen = np.flatnonzero(self.inside(pred))
            pi, sj = self.match(pred[seen], radius or self.match_px)
            if len(pi) < max(self.min_matches, 4):
                return None
            if radius is None:
                break
            R, f = self.fit(V[near[seen[pi]]], self.xy[sj], f)
        # chance of k - 4 matches (the quad's own four aside) among the other stars in view
        k, n = len(pi), len(seen)
        log10_fa = (float(binom.logsf(k - 5, n - 4, self.p_chance)) / np.log(10)
                    + np.log10(self.n_tried))
        if not log10_fa <= np.log10(self.false_alarm):
            return None
        resid = np.linalg.norm(pred[seen[pi]] - self.xy[sj], axis=1)
        ra, dec, roll = rotation_pointing(R)
        return BlindSolution(ra, dec, roll, float(f), bool(np.linalg.det(R) < 0), int(k),
                             self.rows[sj].astype(np.int64),
                             self.index.star_row[near[seen[pi]]].astype(np.int64),
                             float(np.sqrt(np.mean(resid**2))), log10_fa)
