"""Sky directions: unit vectors, separations, apparent star directions in ITRS (DESIGN)."""

from __future__ import annotations

import astropy.units as u
import erfa
import numpy as np
import pytest
from astropy.coordinates import AltAz, SkyCoord
from astropy.time import Time

from geometry import (
    angular_separation,
    itrs_to_radec_deg,
    radec_to_unit,
    star_unit_vectors_itrs,
    unit_to_radec,
)

T_PAPER = Time("2012-10-22T22:30:00", scale="utc")
ARCSEC = np.pi / 180 / 3600
# Vega (Hipparcos, ICRS J2000) and Table 1 star 1 (epoch 2012.809)
VEGA = (279.23473479, 38.78368896)
TABLE1_STAR1 = (15.0 * (1 + 7 / 60 + 59.992 / 3600), 30 + 27 / 60 + 15.523 / 3600)


def _altaz_from_itrs(u_itrs, station):
    e, n, up = station.enu_basis
    alt = np.arcsin(np.clip(u_itrs @ up, -1, 1))
    az = np.mod(np.arctan2(u_itrs @ e, u_itrs @ n), 2 * np.pi)
    return alt, az


def test_radec_to_unit_and_back_roundtrip():
    rng = np.random.default_rng(1)
    ra = rng.uniform(0, 2 * np.pi, 100)
    dec = rng.uniform(-np.pi / 2, np.pi / 2, 100)
    ra2, dec2 = unit_to_radec(radec_to_unit(ra, dec))
    np.testing.assert_allclose(ra2, ra, atol=1e-12)
    np.testing.assert_allclose(dec2, dec, atol=1e-12)


def test_radec_to_unit_shapes_scalar_and_array():
    assert radec_to_unit(0.1, 0.2).shape == (3,)
    assert radec_to_unit(np.zeros(5), np.zeros(5)).shape == (5, 3)


def test_angular_separation_is_accurate_for_tiny_angles():
    u1 = radec_to_unit(1.0, 0.5)
    u2 = radec_to_unit(1.0, 0.5 + 1e-10)
    assert angular_separation(u1, u2) == pytest.approx(1e-10, rel=1e-6)
    assert angular_separation([1, 0, 0], [-1, 0, 0]) == pytest.approx(np.pi)


@pytest.mark.parametrize("name, radec", [("Vega", VEGA), ("Table 1 star 1", TABLE1_STAR1)])
def test_star_direction_agrees_with_astropy_altaz(name, radec, paper_feleacu):
    u_itrs = star_unit_vectors_itrs(radec[0], radec[1], T_PAPER, location=paper_feleacu)
    alt, az = _altaz_from_itrs(u_itrs, paper_feleacu)
    ref = SkyCoord(ra=radec[0] * u.deg, dec=radec[1] * u.deg, frame="icrs").transform_to(
        AltAz(obstime=T_PAPER, location=paper_feleacu.location, pressure=0 * u.hPa)
    )
    u_ref = radec_to_unit(ref.az.rad, ref.alt.rad)
    u_ours = radec_to_unit(az, alt)
    sep = angular_separation(u_ours, u_ref) / ARCSEC
    print(f"{name}: alt {np.degrees(alt):.4f} deg, az {np.degrees(az):.4f} deg; "
          f"ENU vs astropy AltAz {sep * 1e6:.1f} micro-arcsec")
    assert sep < 0.5


def test_star_unit_vectors_scalar_and_array_agree():
    one = star_unit_vectors_itrs(VEGA[0], VEGA[1], T_PAPER)
    many = star_unit_vectors_itrs([VEGA[0], TABLE1_STAR1[0]], [VEGA[1], TABLE1_STAR1[1]], T_PAPER)
    assert one.shape == (3,)
    assert many.shape == (2, 3)
    np.testing.assert_allclose(many[0], one, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(many, axis=1), 1.0, atol=1e-15)


def test_star_unit_vectors_accept_one_obstime_per_row(paper_marisel):
    times = T_PAPER + np.array([0.0, 600.0, 3600.0]) * u.s
    ras = np.full(3, TABLE1_STAR1[0])
    decs = np.full(3, TABLE1_STAR1[1])
    rows = star_unit_vectors_itrs(ras, decs, times, location=paper_marisel)
    for k in range(3):
        single = star_unit_vectors_itrs(ras[k], decs[k], times[k], location=paper_marisel)
        np.testing.assert_allclose(rows[k], single, atol=1e-14)
    # the sky turns: 10 minutes move the star by ~2.5 deg x cos(dec)
    assert angular_separation(rows[0], rows[1]) > np.radians(2.0)


def test_stars_are_annually_aberrated():
    """Apparent ITRS place vs the catalog vector rotated by Earth orientation alone."""
    u_app = star_unit_vectors_itrs(TABLE1_STAR1[0], TABLE1_STAR1[1], T_PAPER)
    tt, ut1 = T_PAPER.tt, T_PAPER.ut1
    c2t = erfa.c2t06a(tt.jd1, tt.jd2, ut1.jd1, ut1.jd2, 0.0, 0.0)  # no polar motion
    u_geo = c2t @ radec_to_unit(np.radians(TABLE1_STAR1[0]), np.radians(TABLE1_STAR1[1]))
    sep = angular_separation(u_app, u_geo) / ARCSEC
    print(f"aberration + deflection of Table 1 star 1: {sep:.2f} arcsec")
    assert 5.0 < sep < 21.0


def test_proper_motion_moves_star_from_reference_epoch():
    pm_dec = 1000.0  # mas/yr, 10 years -> 10 arcsec north
    ref_epoch = T_PAPER - 10 * u.year
    moved = star_unit_vectors_itrs(
        TABLE1_STAR1[0], TABLE1_STAR1[1], T_PAPER, pm_ra_cosdec_mas_yr=0.0,
        pm_dec_mas_yr=pm_dec, ref_epoch=ref_epoch,
    )
    shifted = star_unit_vectors_itrs(TABLE1_STAR1[0], TABLE1_STAR1[1] + 10.0 / 3600, T_PAPER)
    assert angular_separation(moved, shifted) / ARCSEC < 1e-3


def test_proper_motion_accepts_julian_year_epoch():
    a = star_unit_vectors_itrs(*VEGA, T_PAPER, pm_ra_cosdec_mas_yr=200.94,
                               pm_dec_mas_yr=286.23, ref_epoch=2000.0)
    b = star_unit_vectors_itrs(*VEGA, T_PAPER, pm_ra_cosdec_mas_yr=200.94,
                               pm_dec_mas_yr=286.23, ref_epoch="J2000")
    c = star_unit_vectors_itrs(*VEGA, T_PAPER)
    np.testing.assert_allclose(a, b, atol=1e-15)
    # 12.8 yr x 349 mas/yr = 4.5 arcsec
    assert angular_separation(a, c) / ARCSEC == pytest.approx(4.47, abs=0.05)


def test_proper_motion_without_reference_epoch_is_refused():
    with pytest.raises(ValueError):
        star_unit_vectors_itrs(*VEGA, T_PAPER, pm_dec_mas_yr=1.0)


@pytest.mark.parametrize("topocentric", [False, True])
def test_itrs_to_radec_deg_inverts_star_unit_vectors(topocentric, paper_feleacu):
    loc = paper_feleacu if topocentric else None
    ras = np.array([VEGA[0], TABLE1_STAR1[0], 120.0])
    decs = np.array([VEGA[1], TABLE1_STAR1[1], -45.0])
    u_itrs = star_unit_vectors_itrs(ras, decs, T_PAPER, location=loc)
    ra2, dec2 = itrs_to_radec_deg(u_itrs, T_PAPER, location=loc)
    back = radec_to_unit(np.radians(ra2), np.radians(dec2))
    sep = angular_separation(back, radec_to_unit(np.radians(ras), np.radians(decs)))
    assert np.all(sep / ARCSEC < 1e-3)
