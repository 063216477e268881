"""Stations: DMS parsing, WGS84 geodesy, the paper's stations, baseline and ranges (Sec. 7)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from geometry import Station, dms_to_deg, enu_basis_itrs, geodetic_to_itrs_km


def _rows(testdata):
    with open(testdata / "paper_stations_and_ranges.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _stations(testdata):
    out = {}
    for r in _rows(testdata):
        if r["kind"] == "station":
            lat = dms_to_deg(float(r["lat_deg"]), float(r["lat_min"]), float(r["lat_sec"]))
            lon = dms_to_deg(float(r["lon_deg"]), float(r["lon_min"]), float(r["lon_sec"]))
            out[r["name"]] = Station(r["name"], lat, lon, float(r["elevation_m"]))
    return out


def _hand_wgs84_km(lat_deg, lon_deg, h_m):
    a = 6378.137
    f = 1.0 / 298.257223563
    e2 = f * (2.0 - f)
    lat, lon, h = np.radians(lat_deg), np.radians(lon_deg), h_m / 1000.0
    n = a / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return np.array(
        [
            (n + h) * np.cos(lat) * np.cos(lon),
            (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - e2) + h) * np.sin(lat),
        ]
    )


def test_dms_to_deg_takes_sign_from_degrees():
    assert dms_to_deg(46, 42, 36.5) == pytest.approx(46.71013888888889, abs=1e-12)
    assert dms_to_deg(-23, 30, 0) == pytest.approx(-23.5)


def test_dms_to_deg_negative_zero_degrees_is_negative():
    assert dms_to_deg(-0.0, 30, 0) == pytest.approx(-0.5)
    assert dms_to_deg(0.0, 30, 0) == pytest.approx(0.5)


def test_dms_to_deg_explicit_sign_for_integer_zero():
    assert dms_to_deg(0, 30, 0, sign=-1) == pytest.approx(-0.5)
    assert dms_to_deg(0, 30, 0, sign="-") == pytest.approx(-0.5)


def test_dms_to_deg_is_vectorised():
    out = dms_to_deg([10, -10], [30, 30], [0, 0])
    np.testing.assert_allclose(out, [10.5, -10.5])


def test_dms_to_deg_rejects_minutes_out_of_range():
    with pytest.raises(ValueError):
        dms_to_deg(10, 60, 0)


def test_csv_stations_match_the_paper_text(testdata, paper_feleacu, paper_marisel):
    st = _stations(testdata)
    for ref in (paper_feleacu, paper_marisel):
        assert st[ref.name] == ref


def test_ranges_from_marisel_reproduce_the_paper(testdata):
    marisel = _stations(testdata)["marisel"].itrs_km
    for r in _rows(testdata):
        if r["kind"] != "satellite":
            continue
        pos = np.array([float(r["x_km"]), float(r["y_km"]), float(r["z_km"])])
        rng = float(np.linalg.norm(pos - marisel))
        paper = float(r["paper_range_km"])
        print(f"{r['name']}: range from Marisel {rng:.3f} km, paper {paper:.2f} km, "
              f"diff {rng - paper:+.3f} km")
        assert rng == pytest.approx(paper, abs=0.02)


def test_baseline_between_stations_is_about_36_5_km(testdata):
    st = _stations(testdata)
    baseline = float(np.linalg.norm(st["feleacu"].itrs_km - st["marisel"].itrs_km))
    print(f"baseline Feleacu-Marisel: {baseline:.4f} km")
    assert 36.0 < baseline < 37.0


def test_geodetic_conversion_matches_hand_wgs84_formulas(paper_feleacu):
    s = paper_feleacu
    np.testing.assert_allclose(
        s.itrs_km, _hand_wgs84_km(s.lat_deg, s.lon_deg, s.height_m), rtol=0, atol=1e-9
    )
    for lat, lon, h in [(0.0, 0.0, 0.0), (90.0, 0.0, 0.0), (-33.9, 151.2, 58.0)]:
        np.testing.assert_allclose(
            geodetic_to_itrs_km(lat, lon, h), _hand_wgs84_km(lat, lon, h), rtol=0, atol=1e-9
        )


def test_geodetic_to_itrs_km_is_vectorised():
    lat = np.array([0.0, 45.0, -60.0])
    lon = np.array([10.0, -120.0, 200.0])
    out = geodetic_to_itrs_km(lat, lon, 100.0)
    assert out.shape == (3, 3)
    for k in range(3):
        np.testing.assert_allclose(out[k], _hand_wgs84_km(lat[k], lon[k], 100.0), atol=1e-9)


def test_station_location_agrees_with_itrs_km(paper_marisel):
    loc = paper_marisel.location
    xyz = np.array([loc.x.to_value("km"), loc.y.to_value("km"), loc.z.to_value("km")])
    np.testing.assert_allclose(xyz, paper_marisel.itrs_km, atol=1e-12)
    assert paper_marisel.itrs_km.shape == (3,)


def test_enu_up_is_the_ellipsoid_normal(paper_feleacu):
    s = paper_feleacu
    basis = enu_basis_itrs(s.lat_deg, s.lon_deg)
    np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-15)
    # moving along "up" changes only the height
    p0 = geodetic_to_itrs_km(s.lat_deg, s.lon_deg, 0.0)
    p1 = geodetic_to_itrs_km(s.lat_deg, s.lon_deg, 1000.0)
    np.testing.assert_allclose(p1 - p0, basis[2], atol=1e-9)
    assert np.linalg.det(basis) == pytest.approx(1.0)


def test_station_rejects_bad_latitude():
    with pytest.raises(ValueError):
        Station("x", 91.0, 0.0, 0.0)
