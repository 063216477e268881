"""Blind solve: which part of the sky a frame shows, with no pointing guess (issue 15).

When a frame's RA/DEC guess is degrees off or absent and its focal length is known only to a
few per cent (lens data), the frame is located by geometric hashing of star patterns, the
idea of astrometry.net (Lang et al. 2010, AJ 139, 1782) and tetra3 (Pettersson, ESA),
written here from their published descriptions:

* an index (:func:`build_index`), made once per catalog and field size and kept in a cache
  (:meth:`PatternIndex.save` / :meth:`PatternIndex.load`), holds the brightest few stars of
  every sky cell and the compact 4-star patterns ("quads") among them, under a code that
  does not change with the pattern's position, rotation, scale or mirror image;
* :func:`solve_blind` forms quads from the frame's brightest sources, brightest first, looks
  their codes up, and checks each matching catalog quad by projecting the index stars
  around the pointing it implies into the frame and counting the sources found there; the
  first pointing whose count is beyond chance (false-alarm odds under 1e-9) is refined on all
  its matched stars and returned.

The index
---------
Sky cells: an equal-angle cube map on unit vectors (no trouble at the poles or at RA 0/360)
with cells half the field's short side. Per cell the ``verify_per_cell`` brightest stars
verify matches and the ``pattern_per_cell`` brightest without a close neighbour (a double
star is one blob in the frame) make patterns, whatever the catalog's depth: a sparse cell
takes fainter stars. A quad's longest side AB lies between ``quad_min_frac`` and
``quad_max_frac`` of the field's short side, its C and D inside the circle on AB and among
the ``quad_members`` brightest stars there (a cap that keeps an all-sky index to a few
million quads: 5.7 million, 128 MB, for 480,000 stars to mag 10 and the paper's 1.7 x 1.1
deg field).

The pattern code
----------------
The four stars are projected (gnomonic) onto the plane tangent to the sky at their mean
direction; A, B are the two farthest apart, and the similarity taking A to 0 and B to 1 puts
C, D at complex ``zC``, ``zD``. The code is ``(Re zC, Im zC, Re zD, Im zD)``, made unique by
three choices: A and B are swapped if ``Re(zC + zD) > 1``, the quad is mirrored
(``z -> conj z``) if ``Im(zC + zD) < 0``, and C and D are swapped if ``Re zC > Re zD``.
Ratios of the quad's own geometry, the code is blind to the focal length, the roll and the
parity: **both parities** are found, and a mirror-reversed camera is told by the sign of the
fitted rotation's determinant. A frame quad near one of the three boundaries is looked up
under each choice it might fall on. Codes are quantised into cells of ``code_tol`` and kept
sorted by cell key, so a lookup is a few binary searches; the codes of the hits are then
recomputed from the star vectors and compared exactly. The quad's angular size gives the
focal length of a match; only matches within the focal tolerance are checked further.

Using it (the caller: calibration)
----------------------------------
1. Once per catalog (a night's catalog or the all-sky default) and field size: compute
   :func:`index_key` of the catalog arrays and parameters; if the archive's cache holds
   ``<key>.npz``, :meth:`PatternIndex.load` it, else :func:`build_index` and
   :meth:`PatternIndex.save` it there. Pass the catalog's stars to a depth that gives a
   few stars per sky cell everywhere (G 10-11 for the paper's field; deeper does no harm),
   *whatever* magnitude range the refinement uses.
2. Per frame whose pointing guess failed or is absent: extract the brightest star-like
   sources (N x 2, brightest first, 0-based (x = column, y = row), say the 60 brightest),
   call :func:`solve_blind` with the header's focal length and its tolerance.
3. A :class:`BlindSolution` is the frame's ICRS TAN pointing: centre, roll, focal length,
   parity (:func:`solution_wcs`, :func:`solution_rotation`), and which sources matched
   which catalog rows. It is good to a few pixels: aberration (up to 20", ~8 px at the
   paper's scale) and lens distortion are ignored. Turn it into an apparent ITRS rotation
   through the rigorous chain and refine it on the reference stars like any search result.

Failure modes: ``None`` when no pattern verified, because the frame shows too few of the
index's stars (clouds, a sparse field of a shallow catalog: with 480,000 stars to mag 10,
about 2 % of fields with 20 % of their stars lost), the focal length lies outside the
tolerance, or the time budget is spent. ValueError when the frame's field is far from the
index's (its short side outside 0.6-1.6 times the index's): build an index for it. A wrong
solution needs its chance matches to beat odds of 1e-9; none was seen in the tests (900
frames solved, 60 of false sources or of a sky the index does not hold).

Conventions: pixels 0-based (x = column, y = row); the image centre ``((W-1)/2, (H-1)/2)``
is the tangent point. The camera model is DESIGN's ``c = R u``, ``x = xc + f cx/cz``, with
``u`` an ICRS direction. ``roll_deg`` is the position angle (from north through east) of
the image's +y axis (increasing row) at the centre; the CD matrix of :func:`solution_wcs` is
``s [[p cos r, sin r], [-p sin r, cos r]]`` with ``s = (180/pi)/f`` deg/px, ``r`` the roll
and ``p = -1`` for a mirrored frame (det R = -1), else +1: for an unmirrored frame at roll
0, +y points north and +x east. At a pole, RA and the position angle are taken with
RA = 0.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from dataclasses import dataclass, field
from itertools import chain, combinations, pairwise
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import binom

from geometry.sky import radec_to_unit, unit_to_radec
from schemas._io import atomic_write

__all__ = ["DEFAULTS", "BlindSolution", "PatternIndex", "build_index", "index_key",
           "solution_rotation", "solution_wcs", "solve_blind"]

FORMAT_VERSION = 1
_PAIRS = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
_OTHERS = np.array([(2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1)])
_CODE_OFFSET = np.array([0.1, 0.6, 0.1, 0.6])  # codes live in [0, 1] x [-0.5, 0.5] (x2)
_CODE_SPAN = 1.2
DOUBLE_DMAG = 2.5

#: Index parameters and their defaults (fractions are of the field's short side).
DEFAULTS = dict(
    cell_frac=0.5,  # sky cell side
    pattern_per_cell=4,  # brightest stars of a cell that make quads
    verify_per_cell=12,  # brightest stars of a cell that verify a match
    quad_min_frac=0.3,  # quad size (its longest side AB), smallest ...
    quad_max_frac=0.7,  # ... and largest
    quad_members=3,  # C, D from the brightest this many stars inside AB's circle (0: all)
    code_tol=0.01,  # code match tolerance (radius in code space)
    double_frac=1.0 / 300,  # pattern stars with a neighbour closer than this are left out
)


# --------------------------------------------------------------------------------------------
# Small geometry
# --------------------------------------------------------------------------------------------

def _unit_deg(ra_deg, dec_deg) -> np.ndarray:
    return radec_to_unit(np.radians(np.asarray(ra_deg, float)),
                         np.radians(np.asarray(dec_deg, float)))


def _chord(angle_rad):
    return 2.0 * np.sin(0.5 * np.asarray(angle_rad, float))


def _normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _basis(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal e1, e2 of the planes tangent at unit vectors ``m`` (..., 3), with
    (e1, e2, m) right-handed."""
    ref = np.where(np.abs(m[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]),
                   np.array([1.0, 0.0, 0.0]))
    e1 = _normalize(np.cross(ref, m))
    return e1, np.cross(m, e1)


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


# --------------------------------------------------------------------------------------------
# Quad codes
# --------------------------------------------------------------------------------------------

def _tangent_complex(V: np.ndarray) -> np.ndarray:
    """Gnomonic positions (Q, 4) complex, radians, of quads of unit vectors ``V`` (Q, 4, 3)
    on the plane tangent at their mean direction."""
    m = _normalize(V.sum(axis=1))
    e1, e2 = _basis(m)
    p = V / np.einsum("qkj,qj->qk", V, m)[..., None]
    return np.einsum("qkj,qj->qk", p, e1) + 1j * np.einsum("qkj,qj->qk", p, e2)


def _quad_geometry(V: np.ndarray):
    """For quads of unit vectors ``V`` (Q, 4, 3): vertex order (Q, 4) with A, B the farthest
    pair, the complex positions zC, zD in the frame A -> 0, B -> 1, and the length of AB on
    the tangent plane (radians, ~ the angle)."""
    w = _tangent_complex(V)
    d = np.abs(w[:, _PAIRS[:, 0]] - w[:, _PAIRS[:, 1]])
    k = np.argmax(d, axis=1)
    order = np.concatenate([_PAIRS[k], _OTHERS[k]], axis=1)
    wq = np.take_along_axis(w, order, axis=1)
    ab = wq[:, 1] - wq[:, 0]
    zc = (wq[:, 2] - wq[:, 0]) / ab
    zd = (wq[:, 3] - wq[:, 0]) / ab
    return order, zc, zd, np.abs(ab)


def _apply(order, zc, zd, s_ab, s_conj, s_cd):
    """One element of the quad code's symmetry group (swap A/B, mirror, swap C/D)."""
    order = order.copy()
    zc = np.where(s_ab, 1.0 - zc, zc)
    zd = np.where(s_ab, 1.0 - zd, zd)
    order[s_ab, 0], order[s_ab, 1] = order[s_ab, 1], order[s_ab, 0].copy()
    zc = np.where(s_conj, np.conj(zc), zc)
    zd = np.where(s_conj, np.conj(zd), zd)
    zc, zd = np.where(s_cd, zd, zc), np.where(s_cd, zc, zd)
    order[s_cd, 2], order[s_cd, 3] = order[s_cd, 3], order[s_cd, 2].copy()
    return order, zc, zd


def _code(zc, zd) -> np.ndarray:
    return np.stack([zc.real, zc.imag, zd.real, zd.imag], axis=-1)


def _canonical(order, zc, zd):
    s_ab = (zc + zd).real > 1.0
    zc1, zd1 = np.where(s_ab, 1.0 - zc, zc), np.where(s_ab, 1.0 - zd, zd)
    s_conj = (zc1 + zd1).imag < 0.0
    zc2 = np.where(s_conj, np.conj(zc1), zc1)
    zd2 = np.where(s_conj, np.conj(zd1), zd1)
    s_cd = zc2.real > zd2.real
    order, zc, zd = _apply(order, zc, zd, s_ab, s_conj, s_cd)
    return order, _code(zc, zd)


def _variants(order, zc, zd, margin: float):
    """Every form of each quad's code within ``margin`` of being canonical: (quad, order,
    code) rows, the canonical one among them."""
    qs, orders, codes = [], [], []
    n = len(zc)
    for bits in range(8):
        s = [np.full(n, bool(bits & b)) for b in (1, 2, 4)]
        o, c, d = _apply(order, zc, zd, *s)
        ok = ((1.0 - (c + d).real >= -margin) & ((c + d).imag >= -margin)
              & (d.real - c.real >= -margin))
        idx = np.flatnonzero(ok)
        qs.append(idx)
        orders.append(o[idx])
        codes.append(_code(c[idx], d[idx]))
    q = np.concatenate(qs)
    srt = np.argsort(q, kind="stable")
    return q[srt], np.concatenate(orders)[srt], np.concatenate(codes)[srt]


def _code_cells(code: np.ndarray, q: float) -> np.ndarray:
    return np.floor((code + _CODE_OFFSET) / q).astype(np.int64)


def _n_bins(code_tol: float) -> int:
    return int(np.ceil(_CODE_SPAN / code_tol)) + 2


def _key_dtype(nb: int):
    return np.int32 if nb ** 4 < 2 ** 31 else np.int64


def _cell_key(cells: np.ndarray, nb: int) -> np.ndarray:
    c = np.clip(cells, 0, nb - 1)
    return (((c[..., 0] * nb + c[..., 1]) * nb + c[..., 2]) * nb + c[..., 3]).astype(
        _key_dtype(nb))


# --------------------------------------------------------------------------------------------
# The index
# --------------------------------------------------------------------------------------------

def _canonical_arrays(ra_deg, dec_deg, mag):
    ra = np.ascontiguousarray(ra_deg, dtype=np.float64)
    dec = np.ascontiguousarray(dec_deg, dtype=np.float64)
    m = np.ascontiguousarray(mag, dtype=np.float64)
    if not (ra.shape == dec.shape == m.shape and ra.ndim == 1):
        raise ValueError(f"ra_deg, dec_deg and mag must be 1-D arrays of one length, not "
                         f"shapes {ra.shape}, {dec.shape}, {m.shape}")
    return ra, dec, m


def _params(fov_deg, **params) -> dict:
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"unknown index parameter(s) {sorted(unknown)}; known: "
                        f"{sorted(DEFAULTS)}")
    fov = tuple(float(v) for v in fov_deg)
    if len(fov) != 2 or not all(np.isfinite(v) and 0 < v < 60 for v in fov):
        raise ValueError(f"fov_deg must be (width, height) in degrees, each in (0, 60); "
                         f"got {fov_deg!r}")
    out = {k: type(v)(params.get(k, v)) for k, v in DEFAULTS.items()}
    out["fov_deg"] = list(fov)
    if not 0 < out["quad_min_frac"] < out["quad_max_frac"] <= 1.0:
        raise ValueError("need 0 < quad_min_frac < quad_max_frac <= 1")
    return out


def index_key(ra_deg, dec_deg, mag, *, fov_deg: tuple[float, float], **params) -> str:
    """The content key of the index :func:`build_index` would make from these arguments: a
    sha256 of the star arrays (as float64), the parameters and the format version. A cache
    keeps an index under this key; a changed catalog or parameter changes it."""
    ra, dec, m = _canonical_arrays(ra_deg, dec_deg, mag)
    p = _params(fov_deg, **params)
    h = hashlib.sha256()
    h.update(json.dumps({"format": FORMAT_VERSION, **p}, sort_keys=True).encode())
    for a in (ra, dec, m):
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class PatternIndex:
    """Quads of a catalog's brightest stars under their codes (see the module docstring).

    Attributes
    ----------
    star_row : (S,) int64
        Row of each index star in the arrays given to :func:`build_index`.
    star_ra_deg, star_dec_deg : (S,) float64
        ICRS place of each index star: the verification stars, the pattern stars (those in
        quads) first.
    star_mag : (S,) float32
    quads : (Q, 4) int32
        Index-star rows of each quad's A, B, C, D (canonical order), sorted by code cell.
    keys : (Q,) int32 or int64
        Code cell of each quad, ascending (the lookup table).
    params : dict
        Build parameters (:data:`DEFAULTS` plus ``fov_deg``).
    key : str
        Content key (:func:`index_key`).
    """

    star_row: np.ndarray
    star_ra_deg: np.ndarray
    star_dec_deg: np.ndarray
    star_mag: np.ndarray
    quads: np.ndarray
    keys: np.ndarray
    params: dict
    key: str
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def star_vectors(self) -> np.ndarray:
        """ICRS unit vectors (S, 3) of the index stars."""
        if "v" not in self._cache:
            self._cache["v"] = _unit_deg(self.star_ra_deg, self.star_dec_deg)
        return self._cache["v"]

    @property
    def star_tree(self) -> cKDTree:
        if "tree" not in self._cache:
            self._cache["tree"] = cKDTree(self.star_vectors)
        return self._cache["tree"]

    @property
    def code_tol(self) -> float:
        return float(self.params["code_tol"])

    @property
    def fov_deg(self) -> tuple[float, float]:
        return tuple(self.params["fov_deg"])

    @property
    def quad_size_range_rad(self) -> tuple[float, float]:
        """Smallest and largest AB of the quads (radians)."""
        short = np.radians(min(self.fov_deg))
        return short * self.params["quad_min_frac"], short * self.params["quad_max_frac"]

    @property
    def n_pattern_stars(self) -> int:
        """Index stars in at least one quad."""
        return int(np.count_nonzero(np.bincount(self.quads.ravel()))) if len(self) else 0

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in (self.star_row, self.star_ra_deg, self.star_dec_deg,
                                      self.star_mag, self.quads, self.keys))

    def __len__(self) -> int:
        return len(self.quads)

    def quad_codes(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Canonical codes (K, 4) and AB sizes (K,) in radians of the quads ``rows``."""
        q = self.quads[rows]
        w = _tangent_complex(self.star_vectors[q])
        ab = w[:, 1] - w[:, 0]
        zc, zd = (w[:, 2] - w[:, 0]) / ab, (w[:, 3] - w[:, 0]) / ab
        flip = (zc + zd).imag < 0
        zc, zd = np.where(flip, np.conj(zc), zc), np.where(flip, np.conj(zd), zd)
        return _code(zc, zd), np.abs(ab)

    def lookup(self, codes: np.ndarray, tol: float | None = None):
        """Index quads whose code lies within ``tol`` (default: the build's ``code_tol``) of
        each of ``codes`` (K, 4): (query row, index quad row, quad AB size in radians)."""
        tol = self.code_tol if tol is None else float(tol)
        codes = np.asarray(codes, float).reshape(-1, 4)
        q, nb = self.code_tol, _n_bins(self.code_tol)
        lo = _code_cells(codes - tol, q)
        span = _code_cells(codes + tol, q) - lo
        rows, los, his = [], [], []
        steps = range(int(span.max()) + 1) if len(codes) else range(0)
        for delta in np.array(np.meshgrid(*[steps] * 4, indexing="ij")).reshape(4, -1).T:
            ok = np.flatnonzero(np.all(delta <= span, axis=1))
            key = _cell_key(lo[ok] + delta, nb)
            left = np.searchsorted(self.keys, key, "left")
            right = np.searchsorted(self.keys, key, "right")
            hit = right > left
            rows.append(ok[hit])
            los.append(left[hit])
            his.append(right[hit])
        empty = np.zeros(0, np.int64)
        if not rows:
            return empty, empty, np.zeros(0)
        rows, los, his = np.concatenate(rows), np.concatenate(los), np.concatenate(his)
        n = his - los
        qi = np.repeat(rows, n)
        j = np.repeat(los - np.r_[0, np.cumsum(n)[:-1]], n) + np.arange(int(n.sum()))
        if len(j) == 0:
            return empty, empty, np.zeros(0)
        code, ab = self.quad_codes(j)
        close = np.sum((code - codes[qi]) ** 2, axis=1) <= tol * tol
        return qi[close], j[close], ab[close]

    def save(self, path) -> Path:
        """Write the index to one ``.npz`` file (uncompressed), atomically: a temporary file
        in the same folder, renamed over ``path``."""
        path = Path(path)
        meta = json.dumps({"format": FORMAT_VERSION, "key": self.key, "params": self.params},
                          sort_keys=True)
        with atomic_write(path, "wb", durable=False) as fh:
            np.savez(fh, meta=np.frombuffer(meta.encode(), np.uint8), star_row=self.star_row,
                     star_ra_deg=self.star_ra_deg, star_dec_deg=self.star_dec_deg,
                     star_mag=self.star_mag, quads=self.quads, keys=self.keys)
        return path

    @classmethod
    def load(cls, path) -> PatternIndex:
        """Read an index written by :meth:`save`. Raises ValueError for a file of another
        format version (rebuild it)."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(z["meta"].tobytes().decode())
            if meta.get("format") != FORMAT_VERSION:
                raise ValueError(f"{path}: pattern index format {meta.get('format')!r}, this "
                                 f"code reads format {FORMAT_VERSION}: rebuild the index")
            return cls(z["star_row"], z["star_ra_deg"], z["star_dec_deg"], z["star_mag"],
                       z["quads"], z["keys"], meta["params"], meta["key"])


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
    i, j = tree.query_pairs(_chord(short * p["double_frac"]), output_type="ndarray").T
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
    nb = _n_bins(code_tol)
    out_q, out_k = [np.zeros((0, 4), np.int32)], [np.zeros(0, _key_dtype(nb))]
    near = cKDTree(vp).query_pairs(_chord(hi), output_type="ndarray").reshape(-1, 2)
    # neighbours within hi of each star, brightest (lowest row) first: a CSR table
    chord_ab = np.linalg.norm(vp[near[:, 0]] - vp[near[:, 1]], axis=1)
    src, dst = np.r_[near[:, 0], near[:, 1]], np.r_[near[:, 1], near[:, 0]]
    o = np.argsort(src * np.int64(len(vp)) + dst)
    src, dst, dist = src[o], dst[o], np.r_[chord_ab, chord_ab][o]
    indptr = np.searchsorted(src, np.arange(len(vp) + 1))
    big = chord_ab >= _chord(lo)
    pairs, chord_ab = near[big], chord_ab[big]
    for s in range(0, len(pairs), chunk):
        quads = _quads_of_pairs(vp, pairs[s:s + chunk], chord_ab[s:s + chunk], indptr, dst,
                                dist, members_max)
        if len(quads) == 0:
            continue
        order, zc, zd, _ = _quad_geometry(vp[quads])
        inside = (np.abs(zc - 0.5) <= 0.5) & (np.abs(zd - 0.5) <= 0.5)
        order, code = _canonical(order[inside], zc[inside], zd[inside])
        out_q.append(np.take_along_axis(quads[inside], order, axis=1).astype(np.int32))
        out_k.append(_cell_key(_code_cells(code, code_tol), nb))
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
    ra, dec, m = _canonical_arrays(ra_deg, dec_deg, mag)
    p = _params(fov_deg, **params)
    key = index_key(ra, dec, m, fov_deg=fov_deg, **params)
    ok = np.isfinite(ra) & np.isfinite(dec)
    rows = np.flatnonzero(ok)
    v = _unit_deg(ra[rows], dec[rows])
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


# --------------------------------------------------------------------------------------------
# Solving
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BlindSolution:
    """Where a frame points (ICRS, gnomonic about the image centre), from :func:`solve_blind`.

    Attributes
    ----------
    ra_deg, dec_deg : float
        ICRS direction of the image centre pixel ((W-1)/2, (H-1)/2).
    roll_deg : float
        Position angle (from north through east, [0, 360)) of the image's +y axis
        (increasing row) at the centre.
    focal_px : float
        Fitted focal length (pixels).
    mirrored : bool
        True when the frame is the mirror image of what a det +1 camera sees (R has det -1;
        the WCS CD matrix has a negative determinant).
    n_matched : int
        Sources matched to index stars.
    matched_source_index, matched_star_index : (n_matched,) int64
        Rows of ``sources_xy`` and of the arrays given to :func:`build_index`.
    rms_px : float
        RMS distance between the matched sources and their projected stars.
    log10_false_alarm : float
        log10 of the chance that so many matches arise at random (times the hypotheses
        tried).
    """

    ra_deg: float
    dec_deg: float
    roll_deg: float
    focal_px: float
    mirrored: bool
    n_matched: int
    matched_source_index: np.ndarray
    matched_star_index: np.ndarray
    rms_px: float
    log10_false_alarm: float = float("nan")


def solution_rotation(sol: BlindSolution) -> np.ndarray:
    """The (3, 3) matrix R mapping an ICRS unit vector u to camera axes ``c = R u`` (DESIGN's
    camera model with ICRS in place of ITRS); det R = -1 for a mirrored frame."""
    a, d, r = np.radians([sol.ra_deg, sol.dec_deg, sol.roll_deg])
    b = radec_to_unit(a, d)
    e = np.array([-np.sin(a), np.cos(a), 0.0])
    n = np.array([-np.sin(d) * np.cos(a), -np.sin(d) * np.sin(a), np.cos(d)])
    y = np.sin(r) * e + np.cos(r) * n
    x = (-1.0 if sol.mirrored else 1.0) * (np.cos(r) * e - np.sin(r) * n)
    return np.stack([x, y, b])


def solution_wcs(sol: BlindSolution, width: int, height: int) -> dict[str, float | str]:
    """FITS TAN WCS keywords of a solution: CTYPE, CRVAL (deg), CRPIX (1-based: the centre
    pixel + 1), CD (deg/px), RADESYS. ``CD = s [[p cos r, sin r], [-p sin r, cos r]]`` with
    ``s = (180/pi)/focal_px``, ``r = roll``, ``p = -1`` if mirrored else +1."""
    s = np.degrees(1.0 / sol.focal_px)
    r = np.radians(sol.roll_deg)
    p = -1.0 if sol.mirrored else 1.0
    return {"CTYPE1": "RA---TAN", "CTYPE2": "DEC--TAN", "RADESYS": "ICRS",
            "CRVAL1": float(sol.ra_deg), "CRVAL2": float(sol.dec_deg),
            "CRPIX1": (width - 1) / 2.0 + 1.0, "CRPIX2": (height - 1) / 2.0 + 1.0,
            "CD1_1": float(s * p * np.cos(r)), "CD1_2": float(s * np.sin(r)),
            "CD2_1": float(-s * p * np.sin(r)), "CD2_2": float(s * np.cos(r))}


def _rays(xy: np.ndarray, f, xc: float, yc: float) -> np.ndarray:
    """Unit camera rays (..., 3) of pixels (..., 2) for focal length(s) ``f`` (scalar or
    one per leading row)."""
    f = np.asarray(f, float)[..., None] if np.ndim(f) else f
    v = np.stack([(xy[..., 0] - xc) / f, (xy[..., 1] - yc) / f, np.ones(xy.shape[:-1])],
                 axis=-1)
    return _normalize(v)


def _kabsch(S: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Orthogonal R (det +1 or -1, whichever fits) with ``C_i ~ R S_i``: (K, n, 3) ->
    (K, 3, 3). The parity is free: a mirrored frame gives det -1."""
    U, _, Vt = np.linalg.svd(np.einsum("kni,knj->kij", C, S))
    return U @ Vt


@functools.cache
def _combos(n: int) -> np.ndarray:
    """All 4-subsets of range(n), ordered by their faintest (largest) member (read-only)."""
    c = np.array(list(combinations(range(n), 4)), np.int64).reshape(-1, 4)
    c = c[np.argsort(c[:, 3], kind="stable")]
    c.setflags(write=False)
    return c


def _pointing(R: np.ndarray) -> tuple[float, float, float]:
    """(ra, dec, roll) in degrees of a camera rotation (see :class:`BlindSolution`)."""
    ra, dec = unit_to_radec(R[2])
    e = np.array([-np.sin(ra), np.cos(ra), 0.0])
    n = np.array([-np.sin(dec) * np.cos(ra), -np.sin(dec) * np.sin(ra), np.cos(dec)])
    roll = np.degrees(np.arctan2(R[1] @ e, R[1] @ n)) % 360.0
    return float(np.degrees(ra) % 360.0), float(np.degrees(dec)), float(roll)


@dataclass
class _Frame:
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
        radius = _chord(min(np.arctan(1.05 * self.half_diag / np.min(f)), np.pi / 2))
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
            R = _kabsch(S[None], _rays(xy, f, self.xc, self.yc)[None])[0]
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
        C = _rays(self.xy[src], f, self.xc, self.yc)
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
        ra, dec, roll = _pointing(R)
        return BlindSolution(ra, dec, roll, float(f), bool(np.linalg.det(R) < 0), int(k),
                             self.rows[sj].astype(np.int64),
                             self.index.star_row[near[seen[pi]]].astype(np.int64),
                             float(np.sqrt(np.mean(resid**2))), log10_fa)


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
    xy_all = np.asarray(sources_xy, float).reshape(-1, 2)
    rows = np.flatnonzero(np.isfinite(xy_all).all(axis=1))
    P = min(int(max_sources), len(rows))
    if P < 4 or len(index) == 0:
        return None
    fr = _Frame(xy_all[rows], rows, W, H, index, float(match_px), int(min_matches),
                float(false_alarm))
    rays = _rays(fr.xy[:P], f0, fr.xc, fr.yc)
    lo, hi = index.quad_size_range_rad
    rho_lo, rho_hi = 1.0 - focal_tol, 1.0 / (1.0 - focal_tol)  # true / guess, either way
    tol = index.code_tol
    combos = _combos(P)
    cuts = [0]
    for e in np.searchsorted(combos[:, 3], np.arange(3, P), side="right"):
        if e - cuts[-1] >= 300 or e == len(combos):  # batches of >= 300 quads
            cuts.append(int(e))
    for a, b in pairwise(cuts):
        if time_budget_s is not None and time.perf_counter() - t0 > time_budget_s:
            return None
        batch = combos[a:b]
        order, zc, zd, ab = _quad_geometry(rays[batch])
        g = np.flatnonzero((ab >= lo * rho_lo) & (ab <= hi * rho_hi)
                           & (np.abs(zc - 0.5) <= 0.5 + tol) & (np.abs(zd - 0.5) <= 0.5 + tol))
        if len(g) == 0:
            continue
        qv, ov, cv = _variants(order[g], zc[g], zd[g], 1.5 * tol)
        qi, j, ab_index = index.lookup(cv, tol)
        rho = ab[g[qv[qi]]] / ab_index  # the focal length's true / guess, were they a match
        ok = (rho >= rho_lo * 0.995) & (rho <= rho_hi * 1.005)
        if not ok.any():
            continue
        qi, j = qi[ok], j[ok]
        src = np.take_along_axis(batch[g[qv[qi]]], ov[qi], axis=1)  # sources as A, B, C, D
        stars, f = index.quads[j], f0 * rho[ok]
        for k in fr.screen(src, stars, f):
            sol = fr.accept(src[k], stars[k], f[k])
            if sol is not None:
                return sol
    return None
