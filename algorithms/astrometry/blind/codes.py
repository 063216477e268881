"""The quad code of the blind solve: a 4-star pattern's shape, blind to position, rotation,
scale and mirror image, its canonical form, its near-boundary variants and its code cells
(see the package docstring, "The pattern code")."""

from __future__ import annotations

import numpy as np

from .sphere import normalize, tangent_basis

_PAIRS = np.array([(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)])
_OTHERS = np.array([(2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1)])
_CODE_OFFSET = np.array([0.1, 0.6, 0.1, 0.6])  # codes live in [0, 1] x [-0.5, 0.5] (x2)
_CODE_SPAN = 1.2


def tangent_complex(V: np.ndarray) -> np.ndarray:
    """Gnomonic positions (Q, 4) complex, radians, of quads of unit vectors ``V`` (Q, 4, 3)
    on the plane tangent at their mean direction."""
    m = normalize(V.sum(axis=1))
    e1, e2 = tangent_basis(m)
    p = V / np.einsum("qkj,qj->qk", V, m)[..., None]
    return np.einsum("qkj,qj->qk", p, e1) + 1j * np.einsum("qkj,qj->qk", p, e2)


def quad_geometry(V: np.ndarray):
    """For quads of unit vectors ``V`` (Q, 4, 3): vertex order (Q, 4) with A, B the farthest
    pair, the complex positions zC, zD in the frame A -> 0, B -> 1, and the length of AB on
    the tangent plane (radians, ~ the angle)."""
    w = tangent_complex(V)
    d = np.abs(w[:, _PAIRS[:, 0]] - w[:, _PAIRS[:, 1]])
    k = np.argmax(d, axis=1)
    order = np.concatenate([_PAIRS[k], _OTHERS[k]], axis=1)
    wq = np.take_along_axis(w, order, axis=1)
    ab = wq[:, 1] - wq[:, 0]
    zc = (wq[:, 2] - wq[:, 0]) / ab
    zd = (wq[:, 3] - wq[:, 0]) / ab
    return order, zc, zd, np.abs(ab)


def apply_symmetry(order, zc, zd, s_ab, s_conj, s_cd):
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


def quad_code(zc, zd) -> np.ndarray:
    """The code (..., 4) of complex positions zC, zD: (Re zC, Im zC, Re zD, Im zD)."""
    return np.stack([zc.real, zc.imag, zd.real, zd.imag], axis=-1)


def canonical_code(order, zc, zd):
    """Vertex order and code of each quad in its canonical form (A/B, mirror and C/D
    choices of the package docstring)."""
    s_ab = (zc + zd).real > 1.0
    zc1, zd1 = np.where(s_ab, 1.0 - zc, zc), np.where(s_ab, 1.0 - zd, zd)
    s_conj = (zc1 + zd1).imag < 0.0
    zc2 = np.where(s_conj, np.conj(zc1), zc1)
    zd2 = np.where(s_conj, np.conj(zd1), zd1)
    s_cd = zc2.real > zd2.real
    order, zc, zd = apply_symmetry(order, zc, zd, s_ab, s_conj, s_cd)
    return order, quad_code(zc, zd)


def code_variants(order, zc, zd, margin: float):
    """Every form of each quad's code within ``margin`` of being canonical: (quad, order,
    code) rows, the canonical one among them."""
    qs, orders, codes = [], [], []
    n = len(zc)
    for bits in range(8):
        s = [np.full(n, bool(bits & b)) for b in (1, 2, 4)]
        o, c, d = apply_symmetry(order, zc, zd, *s)
        ok = ((1.0 - (c + d).real >= -margin) & ((c + d).imag >= -margin)
              & (d.real - c.real >= -margin))
        idx = np.flatnonzero(ok)
        qs.append(idx)
        orders.append(o[idx])
        codes.append(quad_code(c[idx], d[idx]))
    q = np.concatenate(qs)
    srt = np.argsort(q, kind="stable")
    return q[srt], np.concatenate(orders)[srt], np.concatenate(codes)[srt]


def code_cells(code: np.ndarray, q: float) -> np.ndarray:
    """Integer cell (..., 4) of codes on a grid of step ``q``."""
    return np.floor((code + _CODE_OFFSET) / q).astype(np.int64)


def n_code_bins(code_tol: float) -> int:
    """Cells per code axis for cells of ``code_tol`` (with one spare either side)."""
    return int(np.ceil(_CODE_SPAN / code_tol)) + 2


def key_dtype(nb: int):
    """Smallest integer type holding the cell keys of ``nb`` cells per axis."""
    return np.int32 if nb ** 4 < 2 ** 31 else np.int64


def cell_key(cells: np.ndarray, nb: int) -> np.ndarray:
    """One integer key per code cell (..., 4), ``nb`` cells per axis (clipped to the grid)."""
    c = np.clip(cells, 0, nb - 1)
    return (((c[..., 0] * nb + c[..., 1]) * nb + c[..., 2]) * nb + c[..., 3]).astype(
        key_dtype(nb))

