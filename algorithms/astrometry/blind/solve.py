"""The blind solve of one frame: quads of its brightest sources, brightest first, looked up
in the pattern index, each match screened and verified (see the package docstring)."""

from __future__ import annotations

import functools
import time
from itertools import combinations, pairwise

import numpy as np

from .codes import code_variants, quad_geometry
from .index import PatternIndex
from .solution import BlindSolution
from .verify import Frame, camera_rays


@functools.cache
def _combos(n: int) -> np.ndarray:
    """All 4-subsets of range(n), ordered by their faintest (largest) member (read-only)."""
    c = np.array(list(combinations(range(n), 4)), np.int64).reshape(-1, 4)
    c = c[np.argsort(c[:, 3], kind="stable")]
    c.setflags(write=False)
    return c


def solve_blind(sources_xy: np.ndarray, width: int, height: int, index: PatternIndex, *,
                focal_px: float, focal_tol: float = 0.05, max_sources: int = 30,
                time_budget_s: float | None = None, match_px: float = 3.0,
                min_matches: int = 8, false_alarm: float = 1e-9) -> BlindSolution | None:
    """Locate a frame on the sky from its brightest sources, with no pointing guess.

    Parameters
    ----------
    sources_xy : (N, 2) array
        Star centroids, brightest first, 0-based pixels (x = column, y = row). All N verify
        a match; the first ``max_sources`` make patterns. Rows with NaN are ignored.
    width, height : int
        Frame size in pixels.
    index : PatternIndex
        Built for about this frame's field of view (:func:`build_index`).
    focal_px : float
        Focal length guess in pixels (lens data).
    focal_tol : float
        Relative uncertainty of ``focal_px``, either way: the guess may be up to
        ``focal_tol`` off the true focal length, or the true one up to ``focal_tol`` off the
        guess (true / guess in [1 - tol, 1 / (1 - tol)]).
    max_sources : int
        How many of the brightest sources make patterns (C(max_sources, 4) quads at most,
        tried brightest first).
    time_budget_s : float, optional
        Give up (return None) after this many seconds of wall time (checked between
        batches of a few hundred quads).
    match_px : float
        A source within this distance of a projected index star matches it.
    min_matches : int
        Fewest matched stars (the quad's four included) of an accepted solution.
    false_alarm : float
        Largest accepted chance that the matches beyond the quad's four arise at random
        (binomial, each star in view landing within ``match_px`` of some source), times
        the number of hypotheses checked so far.

    Returns
    -------
    BlindSolution or None
        The first verified solution, refined on all its matched stars; None when no
        pattern verified (too few index stars in the frame, clouds, the focal length
        outside the tolerance, or the time budget spent).

    Raises
    ------
    ValueError
        For a focal length that is not positive, a tolerance outside [0, 0.5), or a frame
        whose field is far from the one the index was built for (build one for it).
    """
    t0 = time.perf_counter()
    f0, W, H = _checked_frame(focal_px, focal_tol, width, height, index)
    xy_all = np.asarray(sources_xy, float).reshape(-1, 2)
    rows = np.flatnonzero(np.isfinite(xy_all).all(axis=1))
    P = min(int(max_sources), len(rows))
    if P < 4 or len(index) == 0:
        return None
    fr = Frame(xy_all[rows], rows, W, H, index, float(match_px), int(min_matches),
               float(false_alarm))
    rays = camera_rays(fr.xy[:P], f0, fr.xc, fr.yc)
    combos = _combos(P)
    for a, b in pairwise(_batch_cuts(combos, P)):
        if time_budget_s is not None and time.perf_counter() - t0 > time_budget_s:
            return None
        batch = combos[a:b]
        found = _index_matches(batch, rays[batch], index, f0, focal_tol)
        if found is None:
            continue
        src, stars, f = found
        for k in fr.screen(src, stars, f):
            sol = fr.accept(src[k], stars[k], f[k])
            if sol is not None:
                return sol
    return None


def _checked_frame(focal_px, focal_tol, width, height, index: PatternIndex):
    """The focal length and frame size as (float, int, int), checked against the index's
    field (see :func:`solve_blind`, Raises)."""
    f0 = float(focal_px)
    if not (np.isfinite(f0) and f0 > 0):
        raise ValueError(f"focal_px must be positive, not {focal_px!r}")
    if not 0 <= focal_tol < 0.5:
        raise ValueError(f"focal_tol must be in [0, 0.5), not {focal_tol!r}")
    W, H = int(width), int(height)
    ratio = (min(W, H) / f0) / np.radians(min(index.fov_deg))
    if not 0.6 < ratio < 1.6:
        raise ValueError(
            f"the frame's field ({np.degrees(W / f0):.3g} x {np.degrees(H / f0):.3g} deg) is "
            f"far from the index's ({index.fov_deg[0]:.3g} x {index.fov_deg[1]:.3g} deg): "
            f"build an index for this field size")
    return f0, W, H


def _batch_cuts(combos: np.ndarray, P: int) -> list[int]:
    """Bounds of the batches of :func:`_combos` rows tried in turn: at least 300 quads each,
    a batch ending where the faintest member changes."""
    cuts = [0]
    for e in np.searchsorted(combos[:, 3], np.arange(3, P), side="right"):
        if e - cuts[-1] >= 300 or e == len(combos):  # batches of >= 300 quads
            cuts.append(int(e))
    return cuts


def _index_matches(batch, rays, index: PatternIndex, f0: float, focal_tol: float):
    """The index quads matching the frame quads ``batch`` (source rows; ``rays`` their
    camera rays at the focal length guess ``f0``) in code and, within the focal tolerance,
    in size: (sources (K, 4) as A, B, C, D, index stars (K, 4), focal lengths (K,)), or
    None for no match."""
    lo, hi = index.quad_size_range_rad
    rho_lo, rho_hi = 1.0 - focal_tol, 1.0 / (1.0 - focal_tol)  # true / guess, either way
    tol = index.code_tol
    order, zc, zd, ab = quad_geometry(rays)
    g = np.flatnonzero((ab >= lo * rho_lo) & (ab <= hi * rho_hi)
                       & (np.abs(zc - 0.5) <= 0.5 + tol) & (np.abs(zd - 0.5) <= 0.5 + tol))
    if len(g) == 0:
        return None
    qv, ov, cv = code_variants(order[g], zc[g], zd[g], 1.5 * tol)
    qi, j, ab_index = index.lookup(cv, tol)
    rho = ab[g[qv[qi]]] / ab_index  # the focal length's true / guess, were they a match
    ok = (rho >= rho_lo * 0.995) & (rho <= rho_hi * 1.005)
    if not ok.any():
        return None
    qi, j = qi[ok], j[ok]
    src = np.take_along_axis(batch[g[qv[qi]]], ov[qi], axis=1)  # sources as A, B, C, D
    return src, index.quads[j], f0 * rho[ok]
