"""The focal length in pixels from star pairs (paper Sec. 3.2, eq. 1-3): the maths.

For every pair of reference stars (i, j) with known sky directions and measured image positions,

    f(i, j) = l(i, j) / tan(theta(i, j))                          (paper eq. 1)
    l(i, j) = sqrt((x_i - x_j)^2 + (y_i - y_j)^2)                 (paper eq. 2)
    theta(i, j) = angular distance between the stars              (paper eq. 3)

and the camera's focal length is a central value of all the f(i, j). The paper reports the median
(and the mean) over the 276 pairs of its 24 Table 1 stars.

From sky coordinates (:func:`pair_focal_lengths`, :func:`estimate_focal`: a star table, see
:mod:`.star_table`) or from unit directions (:func:`paper_pair_focals`, and its pinhole
generalisation :func:`pinhole_pair_focals`: the stars of a calibrated frame); a
:class:`FocalEstimate` summarises the pair values. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from geometry import angular_separation, radec_to_unit

__all__ = [
    "STD_DDOF",
    "FocalEstimate",
    "estimate_focal",
    "pair_focal_lengths",
    "paper_pair_focals",
    "pinhole_pair_focals",
    "sigma_clipped_mean",
    "summarise",
]

#: Default std ddof: 0 gives 23.63 px on Table 1 (right), ddof=1 gives 23.68 px; the paper
#: prints 22.71 px. Neither reproduces it, ddof=0 is the (slightly) closer of the two.
STD_DDOF = 0


# --------------------------------------------------------------------------------------------
# From sky coordinates (a star table)
# --------------------------------------------------------------------------------------------

def pair_focal_lengths(ra_rad, dec_rad, x, y) -> np.ndarray:
    """Focal length candidates f(i, j) in pixels for all star pairs i < j (paper eq. 1-3).

    Parameters
    ----------
    ra_rad, dec_rad : array_like, shape (n,)
        Sky directions of the stars (rad), all at one epoch.
    x, y : array_like, shape (n,)
        Measured image positions (px).

    Returns
    -------
    numpy.ndarray, shape (n * (n - 1) / 2,)
        ``l / tan(theta)`` for the pairs in ``numpy.triu_indices(n, 1)`` order:
        (0, 1), (0, 2), ..., (1, 2), ...

    Raises
    ------
    ValueError
        Fewer than two stars, arrays of different lengths, non-finite input, or two stars at
        the same sky position.

    Notes
    -----
    theta is computed as atan2(|u_i x u_j|, u_i . u_j) of the unit vectors
    (:func:`geometry.angular_separation`), accurate at every separation. The paper's cosine
    formula (eq. 3), ``acos(sin d_i sin d_j + cos d_i cos d_j cos(RA_i - RA_j))``, is the same
    angle but ill-conditioned for small ones: acos near 1 loses about half the digits (relative
    error ~1e-9 at 1 arcmin, growing as the separation shrinks; 7e-11 on Table 1). Eq. 1 is
    used with tan, not its small-angle form l / theta (which is ~5 px larger here).

    Examples
    --------
    >>> import numpy as np
    >>> f = pair_focal_lengths([0.0, 1e-3], [0.0, 0.0], [0.0, 80.0], [0.0, 0.0])
    >>> round(float(f[0]), 3)
    79999.973
    """
    ra, dec, xs, ys = (np.asarray(a, dtype=float) for a in (ra_rad, dec_rad, x, y))
    if not (ra.ndim == dec.ndim == xs.ndim == ys.ndim == 1):
        raise ValueError("pair_focal_lengths: inputs must be 1-D arrays")
    n = ra.size
    if not (dec.size == xs.size == ys.size == n):
        raise ValueError(f"pair_focal_lengths: arrays of different lengths "
                         f"({ra.size}, {dec.size}, {xs.size}, {ys.size})")
    if n < 2:
        raise ValueError(f"pair_focal_lengths: need at least 2 stars, got {n}")
    if not all(np.isfinite(a).all() for a in (ra, dec, xs, ys)):
        raise ValueError("pair_focal_lengths: non-finite input")
    i, j = np.triu_indices(n, 1)
    u = radec_to_unit(ra, dec)
    theta = angular_separation(u[i], u[j])                          # eq. 3 (robust form)
    if np.any(theta == 0):
        k = int(np.flatnonzero(theta == 0)[0])
        raise ValueError(f"pair_focal_lengths: stars {i[k]} and {j[k]} have the same position")
    length = np.hypot(xs[i] - xs[j], ys[i] - ys[j])                 # eq. 2
    return length / np.tan(theta)                                   # eq. 1


def sigma_clipped_mean(values, nsigma: float = 3.0, max_iter: int = 10) -> float:
    """Mean of the values within ``nsigma`` robust sigmas of the median, iterated.

    The scale is 1.4826 * MAD (the normal-equivalent median absolute deviation); iteration
    stops when no value changes side or after ``max_iter`` rounds.
    """
    v = np.asarray(values, dtype=float)
    keep = np.ones(v.size, dtype=bool)
    for _ in range(max_iter):
        centre = np.median(v[keep])
        scale = 1.4826 * np.median(np.abs(v[keep] - centre))
        new = np.abs(v - centre) <= nsigma * scale if scale > 0 else v == centre
        if np.array_equal(new, keep):
            break
        keep = new
    return float(np.mean(v[keep]))


@dataclass(frozen=True)
class FocalEstimate:
    """Summary of the pair focal lengths of one camera.

    Attributes
    ----------
    median_px : float
        Median of the pair values: the paper's estimate.
    mean_px : float
        Mean of the pair values.
    std_px : float
        Standard deviation of the pair values, ``ddof`` = :data:`STD_DDOF` (0) by default.
    robust_px : float
        3-sigma clipped mean, sigma = 1.4826 * MAD (:func:`sigma_clipped_mean`).
    pairs : int
        Number of star pairs, n (n - 1) / 2.
    values : numpy.ndarray
        The pair values f(i, j), in :func:`pair_focal_lengths` order.
    """

    median_px: float
    mean_px: float
    std_px: float
    robust_px: float
    pairs: int
    values: np.ndarray = field(repr=False, compare=False)

    def summary(self) -> dict:
        """The scalar fields as a JSON-ready dict."""
        return {"median_px": self.median_px, "mean_px": self.mean_px, "std_px": self.std_px,
                "robust_px": self.robust_px, "pairs": self.pairs}


def estimate_focal(ra_rad, dec_rad, x, y, ddof: int = STD_DDOF) -> FocalEstimate:
    """Focal length of one camera from its reference stars (paper Sec. 3.2).

    Parameters are those of :func:`pair_focal_lengths`; ``ddof`` is the delta degrees of
    freedom of ``std_px``.
    """
    values = pair_focal_lengths(ra_rad, dec_rad, x, y)
    return FocalEstimate(
        median_px=float(np.median(values)),
        mean_px=float(np.mean(values)),
        std_px=float(np.std(values, ddof=ddof)) if values.size > ddof else float("nan"),
        robust_px=sigma_clipped_mean(values),
        pairs=int(values.size),
        values=values,
    )


# --------------------------------------------------------------------------------------------
# From unit directions (the stars of a calibrated frame)
# --------------------------------------------------------------------------------------------

def paper_pair_focals(u, xy) -> np.ndarray:
    """``l / tan(theta)`` for all pairs i < j of one frame's stars (paper eq. 1-3).

    ``u`` are unit directions (n, 3), ``xy`` pixels (n, 2); pairs in
    ``numpy.triu_indices(n, 1)`` order. theta is the robust atan2 form of eq. 3.
    """
    u, xy = np.asarray(u, float), np.asarray(xy, float)
    i, j = np.triu_indices(len(u), 1)
    theta = angular_separation(u[i], u[j])
    return np.hypot(*(xy[i] - xy[j]).T) / np.tan(theta)


def pinhole_pair_focals(u, xy, xc: float, yc: float, iterations: int = 4) -> np.ndarray:
    """Per pair, the f for which the pixel rays through ``(xc, yc)`` make the stars' angle.

    Eq. 1 generalised to a pinhole camera: with ``d = (x - xc, y - yc)``, the rays are
    ``(d, f)`` and f solves ``angle((d_i, f), (d_j, f)) = theta(i, j)``. Newton's method from
    the eq. 1 value (which is off by ~phi^2, phi the field angle) converges in 2-3 steps.
    """
    u, xy = np.asarray(u, float), np.asarray(xy, float)
    i, j = np.triu_indices(len(u), 1)
    theta = angular_separation(u[i], u[j])
    d = xy - np.array([xc, yc])
    di, dj = d[i], d[j]
    cross_xy = di[:, 0] * dj[:, 1] - di[:, 1] * dj[:, 0]
    diff = di - dj

    def angle(f):
        # |a x b| with a = (di, f), b = (dj, f): (f (diy - djy), f (djx - dix), cross_xy)
        c = np.sqrt((f * diff[:, 1]) ** 2 + (f * diff[:, 0]) ** 2 + cross_xy ** 2)
        return np.arctan2(c, np.einsum("ij,ij->i", di, dj) + f * f)

    f = np.hypot(*diff.T) / np.tan(theta)
    for _ in range(iterations):
        h = 1e-6 * f
        g = angle(f) - theta
        slope = (angle(f + h) - angle(f - h)) / (2 * h)
        f = f - g / slope
    return f


def summarise(values, ddof: int = STD_DDOF) -> FocalEstimate:
    """Median, mean, std, 3-sigma clipped mean and count of pair values."""
    v = np.asarray(values, float)
    return FocalEstimate(median_px=float(np.median(v)), mean_px=float(np.mean(v)),
                         std_px=float(np.std(v, ddof=ddof)) if v.size > ddof else float("nan"),
                         robust_px=sigma_clipped_mean(v), pairs=int(v.size), values=v)
