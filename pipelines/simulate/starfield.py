"""A synthetic star field: positions, proper motions and a realistic magnitude distribution.

Counts rise by 10**density_slope (about x2.6) per magnitude, as star counts do at moderate
galactic latitude; the images show stars to ``image_mag_limit`` (14) while the catalog file the
pipeline reads stops at ``catalog_mag_limit`` (12), as a real catalog would relative to deep
images.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from geometry import radec_to_unit, unit_to_radec

__all__ = ["sample_magnitudes", "star_field"]


def sample_magnitudes(rng: np.random.Generator, n: int, m_min: float, m_max: float,
                      slope: float) -> np.ndarray:
    """Magnitudes with N(<m) proportional to 10**(slope m) on [m_min, m_max] (inverse CDF)."""
    lo, hi = 10.0 ** (slope * m_min), 10.0 ** (slope * m_max)
    return np.log10(lo + rng.random(n) * (hi - lo)) / slope


def _cap_points(rng, n, ra_deg, dec_deg, radius_deg):
    """Points uniform on the sphere within ``radius_deg`` of (ra, dec)."""
    cos_r = np.cos(np.radians(radius_deg))
    cz = 1.0 - rng.random(n) * (1.0 - cos_r)
    phi = rng.random(n) * 2 * np.pi
    sz = np.sqrt(1.0 - cz**2)
    local = np.stack([sz * np.cos(phi), sz * np.sin(phi), cz], axis=-1)
    z = radec_to_unit(np.radians(ra_deg), np.radians(dec_deg))
    x = np.cross([0.0, 0.0, 1.0], z)
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    u = local @ np.vstack([x, y, z])
    ra, dec = unit_to_radec(u)
    return np.degrees(ra) % 360.0, np.degrees(dec)


def star_field(rng: np.random.Generator, ra_deg: float, dec_deg: float, radius_deg: float, *,
               mag_min: float, mag_max: float, density_mag12_per_deg2: float, slope: float,
               first_id: int, epoch_jyear: float = 2000.0,
               pm_sigma_mas_yr: float = 8.0) -> pd.DataFrame:
    """Stars in a cap around (ra, dec), in the columns of the ``star_catalog`` artifact."""
    area = 2 * np.pi * (1 - np.cos(np.radians(radius_deg))) * (180 / np.pi) ** 2
    per_deg2 = density_mag12_per_deg2 * (10 ** (slope * (mag_max - 12.0))
                                         - 10 ** (slope * (mag_min - 12.0)))
    n = int(rng.poisson(per_deg2 * area))
    ra, dec = _cap_points(rng, n, ra_deg, dec_deg, radius_deg)
    mags = sample_magnitudes(rng, n, mag_min, mag_max, slope)
    return pd.DataFrame({
        "star_id": np.arange(first_id, first_id + n, dtype=np.int64),
        "ra_deg": ra, "dec_deg": dec, "mag": mags.astype(np.float32),
        "pm_ra_cosdec_mas_yr": rng.normal(0, pm_sigma_mas_yr, n).astype(np.float32),
        "pm_dec_mas_yr": rng.normal(0, pm_sigma_mas_yr, n).astype(np.float32),
        "epoch_jyear": np.full(n, epoch_jyear), "catalog": "skyrange-sim",
    })
