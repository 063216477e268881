"""Candidate pixels into objects: connected components, area filter, fragment merging, shape.

Paper Sec. 5, after eq. 21: the pixels that pass the difference rule are labelled into
connected components, components under 10 px are dropped (isolated noise and hot pixels),
and the fragments of one streak (cut by a star's exclusion zone, or too faint in the middle)
are merged into one object. The candidate pixels are few (a few hundred to a few thousand of
millions), so they are labelled as a sparse set rather than as an image.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

__all__ = ["label_pixels", "group_fragments", "measure_objects", "BLOB_COLUMNS"]

#: Columns of one side's objects (the ``candidates`` artifact without pair/side/frame ids).
BLOB_COLUMNS = ["blob_id", "n_px", "n_fragments", "x_px", "y_px", "xw_px", "yw_px", "angle_deg",
                "x0_px", "y0_px", "x1_px", "y1_px", "length_px", "width_px", "mean_dnu",
                "peak_dnu", "bbox_x0", "bbox_y0", "bbox_x1", "bbox_y1", "touches_edge",
                "tentative"]


def _components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected components of the graph on ``n`` nodes with edges (i, j), labelled 0..K-1 in
    order of their lowest node (as scipy's ``connected_components`` labels them).

    Union-find in numpy: each round hooks the higher root of every edge that joins two trees
    onto the lower, then halves paths until every node points at its root. A root is thus
    always its component's lowest node. (scipy's sparse-graph checks cost ~0.2 ms a call,
    more than the few thousand edges of a side's pixels.)
    """
    if n == 0:
        return np.zeros(0, np.int64)
    parent = np.arange(n, dtype=np.int64)
    i, j = np.asarray(i, np.int64), np.asarray(j, np.int64)
    while len(i):
        pi, pj = parent[i], parent[j]
        cross = pi != pj
        if not cross.any():
            break
        i, j, pi, pj = i[cross], j[cross], pi[cross], pj[cross]
        np.minimum.at(parent, np.maximum(pi, pj), np.minimum(pi, pj))
        while True:
            up = parent[parent]
            if np.array_equal(up, parent):
                break
            parent = up
    return np.unique(parent, return_inverse=True)[1].astype(np.int64)


def label_pixels(xs: np.ndarray, ys: np.ndarray, connectivity: int = 8) -> np.ndarray:
    """Connected-component labels (0..K-1) of a sparse set of distinct pixels.

    Equivalent to labelling the binary image with those pixels set (``cv2.connectedComponents``
    with the same connectivity), in time proportional to the number of pixels.
    """
    xs = np.asarray(xs, np.int64)
    ys = np.asarray(ys, np.int64)
    n = len(xs)
    if n == 0:
        return np.zeros(0, np.int64)
    width = int(xs.max()) + 3
    key = (ys + 1) * width + (xs + 1)  # a border column keeps row wrap-around out
    order = np.argsort(key, kind="stable")
    skey = key[order]
    steps = (1, width) if connectivity == 4 else (1, width - 1, width, width + 1)
    ii, jj = [np.arange(n)], [np.arange(n)]
    for step in steps:
        pos = np.searchsorted(skey, skey + step)
        hit = pos < n
        hit[hit] = skey[pos[hit]] == skey[hit] + step
        ii.append(order[hit])
        jj.append(order[pos[hit]])
    return _components(n, np.concatenate(ii), np.concatenate(jj))


def group_fragments(xs: np.ndarray, ys: np.ndarray, labels: np.ndarray,
                    merge_distance_px: float, links=()) -> np.ndarray:
    """Merge components whose pixels come within ``merge_distance_px`` of each other, and the
    components of each pair of labels in ``links`` (parts of one streak farther apart).

    Returns, per pixel, the index of its object (0..G-1, in order of first appearance of the
    component labels). A distance of 0 (and no links) merges nothing.
    """
    labels = np.asarray(labels, np.int64)
    if len(labels) == 0:
        return labels
    _, comp = np.unique(labels, return_inverse=True)
    ncomp = int(comp.max()) + 1
    uniq = np.unique(labels)
    li = np.searchsorted(uniq, [a for a, b in links if a in uniq and b in uniq]).astype(np.int64)
    lj = np.searchsorted(uniq, [b for a, b in links if a in uniq and b in uniq]).astype(np.int64)
    if merge_distance_px > 0 and ncomp > 1:
        tree = cKDTree(np.column_stack([xs, ys]).astype(float))
        pairs = tree.query_pairs(float(merge_distance_px), output_type="ndarray")
        ci, cj = comp[pairs[:, 0]], comp[pairs[:, 1]]
        other = ci != cj
        group = _components(ncomp, np.concatenate([ci[other], li]),
                            np.concatenate([cj[other], lj]))
    elif len(li):
        group = _components(ncomp, li, lj)
    else:
        group = np.arange(ncomp)
    return group[comp]


def _group_sum(g, values, n):
    return np.bincount(g, weights=values, minlength=n)


def _principal_axis(g, dx, dy, n, G: int):
    """Each object's principal axis from its pixels' offsets (dx, dy) from its mean: its angle,
    minor second moment, direction cosines and the extreme projections on it."""
    cxx = _group_sum(g, dx * dx, G) / n
    cyy = _group_sum(g, dy * dy, G) / n
    cxy = _group_sum(g, dx * dy, G) / n
    theta = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    half = 0.5 * (cxx + cyy)
    rad = np.sqrt((0.5 * (cxx - cyy)) ** 2 + cxy ** 2)
    lam_minor = np.clip(half - rad, 0.0, None)
    ct, st = np.cos(theta), np.sin(theta)
    t = dx * ct[g] + dy * st[g]
    tmin = np.full(G, np.inf)
    tmax = np.full(G, -np.inf)
    np.minimum.at(tmin, g, t)
    np.maximum.at(tmax, g, t)
    return theta, lam_minor, ct, st, tmin, tmax


def _bounding_boxes(g, xs, ys, G: int):
    """Each object's inclusive pixel bounding box (x0, y0, x1, y1)."""
    bx0 = np.full(G, np.iinfo(np.int64).max)
    by0 = bx0.copy()
    bx1 = np.full(G, np.iinfo(np.int64).min)
    by1 = bx1.copy()
    xi, yi = np.asarray(xs, np.int64), np.asarray(ys, np.int64)
    np.minimum.at(bx0, g, xi)
    np.minimum.at(by0, g, yi)
    np.maximum.at(bx1, g, xi)
    np.maximum.at(by1, g, yi)
    return bx0, by0, bx1, by1


def measure_objects(xs: np.ndarray, ys: np.ndarray, delta: np.ndarray, obj: np.ndarray,
                    fragments: np.ndarray, near_edge: np.ndarray,
                    tentative: np.ndarray | None = None) -> pd.DataFrame:
    """Per object: size, centroids, principal (elongation) axis, brightness, bounding box.

    Parameters
    ----------
    xs, ys : pixel coordinates of the object pixels.
    delta : the difference ``I_F - I_B`` (eq. 20) at those pixels, DNU.
    obj : object index per pixel (0..G-1).
    fragments : component label per pixel (to count the fragments of each object).
    near_edge : per pixel, True within reach of the image edge or of the region with no
        warped counterpart.
    tentative : per pixel, True where a saturated star's artifact filter kept it only
        tentatively (:meth:`~.saturation.SaturatedStars.rescue`); an object with any such
        pixel is ``tentative``: the stereo match accepts it only beside a confirmed one.

    The axis is the principal axis of the pixel set (second moments about the pixels' mean);
    ``angle_deg`` is measured from +x toward +y in (-90, 90]; the endpoints are where the axis
    leaves the blob (the extreme projections of its pixels), ``length_px`` their distance and
    ``width_px = sqrt(12 lambda_minor)`` the width of a uniform bar with the same spread.

    ``x_px, y_px`` is the centroid of the detected part of the object: the midpoint of its
    extent along the axis (= the midpoint of the endpoints), on the axis through the pixels'
    mean. For a compact blob it is the pixels' mean; for a streak it is not pulled along the
    streak by the holes a star's exclusion zone (eq. 19) or noise cut into it, which move the
    plain pixel mean by up to ~3 px on the simulator. ``xw_px, yw_px`` is the
    intensity-weighted mean of the pixels (weights I_Delta).
    Objects are numbered by decreasing size, then position.
    """
    if len(xs) == 0:
        return pd.DataFrame(columns=BLOB_COLUMNS)
    x = np.asarray(xs, float)
    y = np.asarray(ys, float)
    d = np.asarray(delta, float)
    g = np.asarray(obj, np.int64)
    G = int(g.max()) + 1
    n = np.bincount(g, minlength=G).astype(float)
    mx, my = _group_sum(g, x, G) / n, _group_sum(g, y, G) / n
    w = np.clip(d, 0.0, None)
    sw = _group_sum(g, w, G)
    sw_safe = np.where(sw > 0, sw, 1.0)
    xw = np.where(sw > 0, _group_sum(g, w * x, G) / sw_safe, mx)
    yw = np.where(sw > 0, _group_sum(g, w * y, G) / sw_safe, my)
    dx, dy = x - mx[g], y - my[g]
    theta, lam_minor, ct, st, tmin, tmax = _principal_axis(g, dx, dy, n, G)
    peak = np.full(G, -np.inf)
    np.maximum.at(peak, g, d)
    bx0, by0, bx1, by1 = _bounding_boxes(g, xs, ys, G)
    edge = np.bincount(g, weights=np.asarray(near_edge, float), minlength=G) > 0
    tent = (np.bincount(g, weights=np.asarray(tentative, float), minlength=G) > 0
            if tentative is not None else np.zeros(G, bool))
    # fragments per object: the distinct (object, fragment label) pairs
    frag = np.asarray(fragments, np.int64)
    nfrag = np.bincount(np.unique(g * (int(frag.max()) + 1) + frag) // (int(frag.max()) + 1),
                        minlength=G)
    angle = np.degrees(theta)
    angle = np.where(angle <= -90.0, angle + 180.0, angle)
    tmid = 0.5 * (tmin + tmax)
    columns = {
        "n_px": n.astype(np.int64), "n_fragments": nfrag,
        "x_px": mx + tmid * ct, "y_px": my + tmid * st,
        "xw_px": xw, "yw_px": yw, "angle_deg": angle,
        "x0_px": mx + tmin * ct, "y0_px": my + tmin * st,
        "x1_px": mx + tmax * ct, "y1_px": my + tmax * st,
        "length_px": tmax - tmin, "width_px": np.sqrt(12.0 * lam_minor),
        "mean_dnu": _group_sum(g, d, G) / n, "peak_dnu": peak,
        "bbox_x0": bx0, "bbox_y0": by0, "bbox_x1": bx1, "bbox_y1": by1,
        "touches_edge": edge, "tentative": tent,
    }
    # by decreasing size, then y, then x (a stable sort: ties keep their order); in numpy,
    # the DataFrame made once (pandas' sort and column moves cost ~1.5 ms a side)
    order = np.lexsort((columns["x_px"], columns["y_px"], -columns["n_px"]))
    table = {"blob_id": np.arange(G, dtype=np.int64)}
    table.update((k, v[order]) for k, v in columns.items())
    return pd.DataFrame(table, columns=BLOB_COLUMNS)
