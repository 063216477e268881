"""The pattern index of the blind solve: its parameters, content key and the
:class:`PatternIndex` (lookup by code, save and load; see the package docstring)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from schemas._io import atomic_write

from .codes import cell_key, code_cells, n_code_bins, quad_code, tangent_complex
from .sphere import unit_vectors_deg

FORMAT_VERSION = 1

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



def canonical_arrays(ra_deg, dec_deg, mag):
    ra = np.ascontiguousarray(ra_deg, dtype=np.float64)
    dec = np.ascontiguousarray(dec_deg, dtype=np.float64)
    m = np.ascontiguousarray(mag, dtype=np.float64)
    if not (ra.shape == dec.shape == m.shape and ra.ndim == 1):
        raise ValueError(f"ra_deg, dec_deg and mag must be 1-D arrays of one length, not "
                         f"shapes {ra.shape}, {dec.shape}, {m.shape}")
    return ra, dec, m


def index_params(fov_deg, **params) -> dict:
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
    ra, dec, m = canonical_arrays(ra_deg, dec_deg, mag)
    p = index_params(fov_deg, **params)
    h = hashlib.sha256()
    h.update(json.dumps({"format": FORMAT_VERSION, **p}, sort_keys=True).encode())
    for a in (ra, dec, m):
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class PatternIndex:
    """Quads of a catalog's brightest stars under their codes (see the package docstring).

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
            self._cache["v"] = unit_vectors_deg(self.star_ra_deg, self.star_dec_deg)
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
        w = tangent_complex(self.star_vectors[q])
        ab = w[:, 1] - w[:, 0]
        zc, zd = (w[:, 2] - w[:, 0]) / ab, (w[:, 3] - w[:, 0]) / ab
        flip = (zc + zd).imag < 0
        zc, zd = np.where(flip, np.conj(zc), zc), np.where(flip, np.conj(zd), zd)
        return quad_code(zc, zd), np.abs(ab)

    def lookup(self, codes: np.ndarray, tol: float | None = None):
        """Index quads whose code lies within ``tol`` (default: the build's ``code_tol``) of
        each of ``codes`` (K, 4): (query row, index quad row, quad AB size in radians)."""
        tol = self.code_tol if tol is None else float(tol)
        codes = np.asarray(codes, float).reshape(-1, 4)
        q, nb = self.code_tol, n_code_bins(self.code_tol)
        lo = code_cells(codes - tol, q)
        span = code_cells(codes + tol, q) - lo
        rows, los, his = [], [], []
        steps = range(int(span.max()) + 1) if len(codes) else range(0)
        for delta in np.array(np.meshgrid(*[steps] * 4, indexing="ij")).reshape(4, -1).T:
            ok = np.flatnonzero(np.all(delta <= span, axis=1))
            key = cell_key(lo[ok] + delta, nb)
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

