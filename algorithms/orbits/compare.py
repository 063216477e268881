"""An orbit against another (a catalog element set) in radial / in-track / cross-track.

The RIC (RSW) frame of the orbit's own state (Vallado Sec. 3.3): R along the position, C
along the angular momentum r x v, I = C x R (along the velocity for a circular orbit).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ric_basis", "ric_difference"]


def ric_basis(states: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rows R, I, C (unit vectors) of states (n, 6)."""
    r, v = states[:, :3], states[:, 3:]
    rh = r / np.linalg.norm(r, axis=1, keepdims=True)
    h = np.cross(r, v)
    ch = h / np.linalg.norm(h, axis=1, keepdims=True)
    ih = np.cross(ch, rh)
    return np.stack([rh, ih, ch], axis=1)


def ric_difference(states: np.ndarray, other_km: np.ndarray) -> np.ndarray:
    """(n, 3) radial, in-track, cross-track components of ``states`` minus ``other_km``
    (positions (n, 3) in the same frame), in the RIC frame of ``states``."""
    return np.einsum("nij,nj->ni", ric_basis(states), states[:, :3] - other_km)
