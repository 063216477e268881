"""Building the pattern index: sky cells, the choice of verification and pattern stars, and
the compact quads among the pattern stars (see the package docstring, "The index")."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .codes import canonical_code, cell_key, code_cells, key_dtype, n_code_bins, quad_geometry
from .index import PatternIndex, canonical_arrays, index_key, index_params
from .sphere import chord, unit_vectors_deg

DOUBLE_DMAG = 2.5


def _cell_ids(v: np.ndarray, cell_deg: float) -> np.ndarray:
    """Cell of each unit vector on an equal-angle cube map with cells about ``cell_deg``."""
    n = max(1, int(np.ceil(90.0 / cell_deg)))
    a = np.abs(v)
    axis = np.argmax(a, axis=1)
    rows = np.arange(len(v))
    face = 2 * axis + (v[rows, axis] >= 0)
    other = np.array([[1, 2], [0, 2], [0, 1]])[axis]
    w = a[rows, axis]
    out = face.astype(np.int64)
    for k in (0, 1):
        t = np.arctan(v[rows, other[:, k]] / w) / (np.pi / 2) + 0.5
        out = out * n + np.clip((t * n).astype(np.int64), 0, n - 1)
    return out


def _rank_in_cell(cell: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """Brightness rank (0 = brightest) of each star within its cell; ties by input order."""
    order = np.lexsort((np.arange(len(cell)), mag, cell))
    c = cell[order]
    start = np.r_[0, np.flatnonzero(np.diff(c)) + 1]
    first = np.repeat(start, np.diff(np.r_[start, len(c)]))
    rank = np.empty(len(cell), np.int64)
    rank[order] = np.arange(len(c)) - first
    return rank



def _select_stars(v, mag, p):
    """Verification stars (the brightest ``verify_per_cell`` per cell) and, among them, the
    pattern stars (the brightest ``pattern_per_cell`` without a close neighbour)."""
    short = np.radians(min(p["fov_deg"]))
    cell = _cell_ids(v, np.degrees(short * p["cell_frac"]))
    rank = _rank_in_cell(cell, mag)
    verify = rank < p["verify_per_cell"]
    # a double star is one blob in the frame, centred between its components (a companion
    # over DOUBLE_DMAG fainter moves the centroid by under a tenth of their separation)
    tree = cKDTree(v)
    i, j = tree.query_pairs(chord(short * p["double_frac"]), output_type="ndarray").T
    double = np.zeros(len(v), bool)
    double[i[mag[j] < mag[i] + DOUBLE_DMAG]] = True
    double[j[mag[i] < mag[j] + DOUBLE_DMAG]] = True
    cand = ~double
    rank_p = np.full(len(v), np.iinfo(np.int64).max)
    rank_p[cand] = _rank_in_cell(cell[cand], mag[cand])
    pattern = rank_p < p["pattern_per_cell"]
    return verify | pattern, pattern


def _make_quads(vp: np.ndarray, lo: float, hi: float, members_max: int, code_tol: float,
                chunk: int = 100_000):
    """All compact quads of pattern stars ``vp`` (P, 3), brightest first, with AB in [lo,
    hi] radians and C, D among the ``members_max`` brightest stars inside AB's circle (0:
    any): (Q, 4) int32 rows in canonical order and their code cell keys (Q,)."""
    nb = n_code_bins(code_tol)
    out_q, out_k = [np.zeros((0, 4), np.int32)], [np.zeros(0, key_dtype(nb))]
    near = cKDTree(vp).query_pairs(chord(hi), output_type="ndarray").reshape(-1, 2)
    # neighbours within hi of each star, brightest (lowest row) first: a CSR table
    chord_ab = np.linalg.norm(vp[near[:, 0]] - vp[near[:, 1]], axis=1)
    src, dst = np.r_[near[:, 0], near[:, 1]], np.r_[near[:, 1], near[:, 0]]
    o = np.argsort(src * np.int64(len(vp)) + dst)
    src, dst, dist = src[o], dst[o], np.r_[chord_ab, chord_ab][o]
    indptr = np.searchsorted(src, np.arange(len(vp) + 1))
    big = chord_ab >= chord(lo)
    pairs, chord_ab = near[big], chord_ab[big]
    for s in range(0, len(pairs), chunk):
        quads = _quads_of_pairs(vp, pairs[s:s + chunk], chord_ab[s:s + chunk], indptr, dst,
                                dist, members_max)
        if len(quads) == 0:
            continue
        order, zc, zd, _ = quad_geometry(vp[quads])
        inside = (np.abs(zc - 0.5) <= 0.5) & (np.abs(zd - 0.5) <= 0.5)
        order, code = canonical_code(order[inside], zc[inside], zd[inside])
        out_q.append(np.take_along_axis(quads[inside], order, axis=1).astype(np.int32))
        out_k.append(cell_key(code_cells(code, code_tol), nb))
    quads, keys = np.concatenate(out_q), np.concatenate(out_k)
    srt = np.argsort(keys, kind="stable")
    return quads[srt], keys[srt]


def _quads_of_pairs(vp, pairs, chord_ab, indptr, nbr, dist, members_max):
    """Candidate quads (A, B, C, D) of the pairs (A, B): C, D inside AB's circle, among A's
    neighbours ``nbr[indptr[A]:indptr[A + 1]]`` (at chord distances ``dist``): those inside
    the circle lie within AB of A."""
    a, b = pairs[:, 0], pairs[:, 1]
    deg = indptr[a + 1] - indptr[a]
    owner = np.repeat(np.arange(len(pairs)), deg)
    first = np.r_[0, np.cumsum(deg)[:-1]]
    at = np.repeat(indptr[a] - first, deg) + np.arange(int(deg.sum()))
    close = dist[at] < chord_ab[owner]
    owner, cand = owner[close], nbr[at[close]]
    mid = 0.5 * (vp[a] + vp[b])  # the circle's centre, and its radius |AB| / 2 (chords)
    r2 = 0.25 * np.sum((vp[a] - vp[b]) ** 2, axis=1)
    inside = (np.sum((vp[cand] - mid[owner]) ** 2, axis=1) <= r2[owner] * (1 + 1e-9)) & (
        cand != b[owner])
    owner, cand = owner[inside], cand[inside]
    sizes = np.bincount(owner, minlength=len(pairs))
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    if members_max:  # the brightest members (rows are in order of brightness)
        sizes = np.minimum(sizes, members_max)
    quads = [np.zeros((0, 4), np.int64)]
    for m in np.unique(sizes[sizes >= 2]):
        g = np.flatnonzero(sizes == m)
        mat = cand[starts[g][:, None] + np.arange(m)]
        iu, ju = np.triu_indices(m, 1)
        cd = np.stack([mat[:, iu], mat[:, ju]], axis=-1).reshape(-1, 2)
        quads.append(np.concatenate([np.repeat(pairs[g], len(iu), axis=0), cd], axis=1))
    return np.concatenate(quads)


def build_index(ra_deg, dec_deg, mag, *, fov_deg: tuple[float, float],
                **params) -> PatternIndex:
    """Build the pattern index of a catalog for frames of about ``fov_deg`` (width, height).

    Parameters
    ----------
    ra_deg, dec_deg : (N,) array
        ICRS places of the catalog's stars (all-sky or one part of the sky), degrees.
    mag : (N,) array
        Magnitudes (NaN counts as faintest). Only the brightest stars of each sky cell are
        used, so the catalog may go deeper than needed.
    fov_deg : (float, float)
        Field of view (width, height) in degrees of the frames to solve, at the nominal
        focal length. :func:`solve_blind` takes frames whose short side is 0.6 to 1.6 times
        the index's (tested from 0.7 to 1.4).
    **params
        Overrides of :data:`DEFAULTS`: ``cell_frac`` (sky cell side, fraction of the
        field's short side), ``pattern_per_cell``, ``verify_per_cell``, ``quad_min_frac``
        and ``quad_max_frac`` (quad size range), ``quad_members`` (0: every pair of stars
        inside AB's circle; more quads, a larger index), ``code_tol``, ``double_frac``.

    Raises
    ------
    ValueError
        For arrays of different lengths or a field of view outside (0, 60) deg.
    TypeError
        For an unknown parameter.

    Returns
    -------
    PatternIndex
    """
    ra, dec, m = canonical_arrays(ra_deg, dec_deg, mag)
    p = index_params(fov_deg, **params)
    key = index_key(ra, dec, m, fov_deg=fov_deg, **params)
    ok = np.isfinite(ra) & np.isfinite(dec)
    rows = np.flatnonzero(ok)
    v = unit_vectors_deg(ra[rows], dec[rows])
    mm = np.where(np.isfinite(m[rows]), m[rows], np.inf)
    keep, pattern = _select_stars(v, mm, p) if len(rows) else (np.zeros(0, bool),) * 2
    # index stars: pattern stars first (brightest first), then the other verification stars
    sel = np.flatnonzero(keep)
    sel = sel[np.lexsort((mm[sel], ~pattern[sel]))]
    n_pat = int(pattern[sel].sum())
    short = np.radians(min(p["fov_deg"]))
    quads, keys = _make_quads(v[sel[:n_pat]], short * p["quad_min_frac"],
                              short * p["quad_max_frac"], p["quad_members"], p["code_tol"])
    r = rows[sel]
    return PatternIndex(r.astype(np.int64), ra[r], dec[r], m[r].astype(np.float32), quads,
                        keys, p, key)

