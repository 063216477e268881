"""TLE reading, SGP4 propagation (TEME, ITRS) and the paper's predicted ranges (Table 2)."""

from __future__ import annotations

import csv
import time
import warnings
from pathlib import Path

import astropy.units as u
import numpy as np
import pytest
import sgp4
from astropy.coordinates import ITRS, TEME, CartesianDifferential, CartesianRepresentation
from astropy.time import Time

from geometry import (
    Tle,
    TleError,
    TleWarning,
    angular_separation,
    apparent_direction_itrs,
    light_time_s,
    parse_tles,
    propagate_itrs,
    propagate_teme,
    read_tles,
    teme_to_itrs_matrices,
    topocentric_range_km,
)

SGP4_DIR = Path(sgp4.__file__).resolve().parent
TLE_NAME = "tle_2012-10-22_gnss_molniya.txt"
L1 = "1 06251U 62025E   06176.82412014  .00008885  00000-0  12808-3 0  3985"
L2 = "2 06251  58.0579  54.0425 0030035 139.1568 221.1854 15.56387291  6774"


def _verification_blocks():
    """tcppver.out as {block index: (satnum, [(tsince_min, r(3), v(3)), ...])}."""
    blocks = []
    for line in (SGP4_DIR / "tcppver.out").read_text().splitlines():
        fields = line.split()
        if len(fields) == 2 and fields[1] == "xx":
            blocks.append((int(fields[0]), []))
        elif len(fields) >= 7 and blocks:
            vals = [float(v) for v in fields[:7]]
            blocks[-1][1].append((vals[0], np.array(vals[1:4]), np.array(vals[4:7])))
    return blocks


def _verification_pairs():
    """Line pairs of SGP4-VER.TLE in file order (the order of tcppver.out's blocks)."""
    lines = [ln.rstrip() for ln in (SGP4_DIR / "SGP4-VER.TLE").read_text().splitlines()]
    return [(a, b) for a, b in zip(lines, lines[1:], strict=False)
            if a.startswith("1 ") and b.startswith("2 ")]


def test_read_tles_parses_three_line_file(testdata):
    tles = read_tles(testdata / TLE_NAME)
    assert len(tles) == 232
    names = {t.name: t for t in tles}
    navstar = names["NAVSTAR 38 (USA 126)"]
    assert navstar.satnum == 23953
    assert navstar.line1.startswith("1 23953U") and len(navstar.line1) == 69
    assert abs((navstar.epoch - Time("2012-10-20T18:04:41", scale="utc")).sec) < 1.0


def test_read_tles_parses_bare_two_line_file(tmp_path):
    path = tmp_path / "two.txt"
    path.write_text(f"{L1}\n{L2}\n\n{L1}\r\n{L2}\r\n")
    tles = read_tles(path)
    assert [t.satnum for t in tles] == [6251, 6251]
    assert tles[0].name == ""


def test_read_tles_accepts_3le_zero_prefixed_names(tmp_path):
    path = tmp_path / "three.txt"
    path.write_text(f"0 DELTA 1 DEB\n{L1}\n{L2}\n")
    assert read_tles(path)[0].name == "DELTA 1 DEB"


def test_read_tles_bad_checksum_names_file_and_line(tmp_path):
    path = tmp_path / "bad.txt"
    bad2 = L2[:68] + str((int(L2[68]) + 1) % 10)
    path.write_text(f"GOOD\n{L1}\n{L2}\nBAD\n{L1}\n{bad2}\n")
    with pytest.raises(TleError, match=rf"{path.name}:6: checksum"):
        read_tles(path)


def test_read_tles_non_strict_skips_and_reports_bad_sets(tmp_path):
    path = tmp_path / "bad.txt"
    bad1 = L1[:68] + str((int(L1[68]) + 3) % 10)
    path.write_text(f"BAD\n{bad1}\n{L2}\nGOOD\n{L1}\n{L2}\n")
    errors: list = []
    tles = read_tles(path, strict=False, errors=errors)
    assert [t.name for t in tles] == ["GOOD"]
    assert len(errors) == 1 and ":2: checksum" in str(errors[0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert len(read_tles(path, strict=False)) == 1
    assert any(issubclass(w.category, TleWarning) for w in caught)


def test_read_tles_rejects_mismatched_catalog_numbers():
    other = "2 06252" + L2[7:68]
    from geometry.orbits import tle_checksum

    other += str(tle_checksum(other))
    with pytest.raises(TleError, match="catalog number"):
        parse_tles([L1, other])


def test_sgp4_verification_file_rejects_its_bad_checksum_and_suborbital_sets():
    errors: list = []
    tles = read_tles(SGP4_DIR / "SGP4-VER.TLE", strict=False, errors=errors)
    assert len(tles) == 29 and len(errors) == 4
    assert {5, 4632} <= {t.satnum for t in tles}
    assert sum("checksum" in str(e) for e in errors) == 3
    # 28872, "sub-orbital case, decays in 50 minutes": perigee ~50 km below the surface
    (suborbital,) = [str(e) for e in errors if "checksum" not in str(e)]
    assert "SGP4-VER.TLE:87: perigee -" in suborbital


def test_propagate_teme_matches_sgp4_verification_vectors():
    blocks = _verification_blocks()
    pairs = _verification_pairs()
    assert len(blocks) == len(pairs)
    checked = set()
    worst_r = worst_v = 0.0
    for (satnum, rows), (l1, l2) in zip(blocks, pairs, strict=True):
        parsed = parse_tles([l1, l2], strict=False, errors=[])
        if not parsed:
            continue  # the deliberately corrupted sets
        tle = parsed[0]
        assert tle.satnum == satnum
        s = tle.satrec()
        tsince = np.array([r[0] for r in rows])
        times = Time(s.jdsatepoch, s.jdsatepochF + tsince / 1440.0, format="jd", scale="utc")
        prop = propagate_teme([tle], times)
        ok = prop.error[0] == 0
        for k in np.flatnonzero(ok):
            worst_r = max(worst_r, np.abs(prop.position_km[0, k] - rows[k][1]).max())
            worst_v = max(worst_v, np.abs(prop.velocity_km_s[0, k] - rows[k][2]).max())
        if ok.all():
            checked.add(satnum)
    print(f"{len(checked)} verification satellites, worst |dr| {worst_r:.1e} km, "
          f"|dv| {worst_v:.1e} km/s")
    assert {5, 4632} <= checked
    assert worst_r < 1e-6
    assert worst_v < 1e-8


def test_propagation_errors_are_reported_not_raised():
    tle = parse_tles([L1, L2])[0]
    times = tle.epoch + np.array([0.0, 100.0, 3000.0]) * u.day  # decayed by then
    prop = propagate_teme(tle, times)
    assert prop.error.shape == (1, 3)
    assert prop.error[0, 0] == 0 and prop.error[0, 2] != 0
    assert np.isnan(prop.position_km[0, 2]).all()
    assert np.isnan(propagate_itrs(tle, times).position_km[0, 2]).all()


def test_propagate_shapes_for_scalar_and_array_times(testdata):
    tles = read_tles(testdata / TLE_NAME)[:5]
    t = Time("2012-10-22T22:30:00", scale="utc")
    assert propagate_itrs(tles, t).position_km.shape == (5, 1, 3)
    prop = propagate_itrs(tles, t + np.arange(4) * u.min)
    assert prop.position_km.shape == (5, 4, 3)
    assert prop.velocity_km_s.shape == (5, 4, 3)
    assert prop.error.shape == (5, 4)


def test_propagate_itrs_agrees_with_astropy_teme_to_itrs(testdata):
    tle = next(t for t in read_tles(testdata / TLE_NAME) if t.satnum == 23953)
    t = Time("2012-10-22T22:22:44", scale="utc")
    teme = propagate_teme(tle, t)
    rep = CartesianRepresentation(teme.position_km[0, 0] * u.km).with_differentials(
        CartesianDifferential(teme.velocity_km_s[0, 0] * u.km / u.s)
    )
    ref = TEME(rep, obstime=t).transform_to(ITRS(obstime=t))
    ours = propagate_itrs(tle, t)
    np.testing.assert_allclose(ours.position_km[0, 0], ref.cartesian.xyz.to_value(u.km),
                               rtol=0, atol=1e-7)
    v_ref = ref.velocity.d_xyz.to_value(u.km / u.s)
    np.testing.assert_allclose(ours.velocity_km_s[0, 0], v_ref, rtol=0, atol=1e-9)


def _table2(testdata):
    with open(testdata / "paper_table2_observations.csv", newline="") as fh:
        return list(csv.DictReader(fh))


PASSES = [
    ("COSMOS 2457 (GLONASS)", 0.001),
    ("COSMOS 2466 (GLONASS)", 0.001),
    ("NAVSTAR 38 (USA 126)", 0.001),
    ("NAVSTAR 44 (USA 135)", 0.001),
    ("MOLNIYA 3-41", 0.01),
    ("MOLNIYA 1-91", 0.001),
]


@pytest.mark.parametrize("catalog_name, rel_tol", PASSES)
def test_predicted_ranges_from_feleacu_reproduce_paper_table2(
    catalog_name, rel_tol, testdata, paper_feleacu
):
    row = next(r for r in _table2(testdata) if r["catalog_name"] == catalog_name)
    tle = next(t for t in read_tles(testdata / TLE_NAME) if t.name == catalog_name)
    start = Time(row["start_utc"], scale="utc")
    end = Time(row["end_utc"], scale="utc")
    n = int(np.floor((end - start).to_value(u.s) / 8.0 + 1e-6))
    times = start + np.arange(n + 1) * 8.0 * u.s
    prop = propagate_itrs(tle, times)
    assert (prop.error == 0).all()
    rng = topocentric_range_km(prop.position_km[0], paper_feleacu.itrs_km)
    paper = float(row["mean_predicted_range_km"])
    rel = (rng.mean() - paper) / paper
    print(f"{row['satellite']} ({catalog_name}): mean SGP4 range {rng.mean():.2f} km, "
          f"paper {paper:.2f} km, {100 * rel:+.3f} % ({n + 1} samples)")
    assert abs(rel) < rel_tol


def test_light_time_at_20000_km():
    assert light_time_s([20000.0, 0, 0], [0, 0, 0.0]) == pytest.approx(0.066713, rel=1e-4)
    rng = topocentric_range_km(np.zeros((2, 4, 3)) + [1.0, 2, 2], [0, 0, 0.0])
    assert rng.shape == (2, 4) and np.all(rng == 3.0)


@pytest.mark.bench
def test_propagate_itrs_15000_satellites_one_time_is_fast(testdata):
    base = read_tles(testdata / TLE_NAME)
    tles = (base * (15000 // len(base) + 1))[:15000]
    t = Time("2012-10-22T22:30:00", scale="utc")
    propagate_itrs(tles[:2], t)  # load the IERS table once
    t0 = time.perf_counter()
    prop = propagate_itrs(tles, t)
    elapsed = time.perf_counter() - t0
    print(f"propagate_itrs: 15,000 satellites x 1 time in {elapsed:.3f} s")
    assert prop.position_km.shape == (15000, 1, 3)
    assert elapsed < 3.0


def test_tle_is_a_frozen_record():
    tle = Tle("X", L1, L2, 6251)
    with pytest.raises(AttributeError):
        tle.name = "Y"


@pytest.mark.parametrize("catalog_name", ["NAVSTAR 38 (USA 126)", "MOLNIYA 1-91"])
def test_apparent_direction_matches_inertial_light_time_computation(
    catalog_name, testdata, paper_feleacu
):
    """Reference: emission-time SGP4 state in TEME (quasi-inertial), observer moved to TEME,
    first-order aberration for the observer's velocity, rotated back to ITRS at reception."""
    tle = next(t for t in read_tles(testdata / TLE_NAME) if t.name == catalog_name)
    row = next(r for r in _table2(testdata) if r["catalog_name"] == catalog_name)
    t = Time(row["start_utc"], scale="utc")
    o = paper_feleacu.itrs_km
    M, Mdot = teme_to_itrs_matrices(t, with_rate=True)
    M, Mdot = M[0], Mdot[0]
    o_in, v_obs = M.T @ o, Mdot.T @ o
    tau = 0.0
    for _ in range(4):
        x_in = propagate_teme(tle, t - tau * u.s).position_km[0, 0]
        tau = np.linalg.norm(x_in - o_in) / 299792.458
    los = (x_in - o_in) / np.linalg.norm(x_in - o_in) + v_obs / 299792.458
    ref = M @ (los / np.linalg.norm(los))

    prop = propagate_itrs(tle, t)
    ours = apparent_direction_itrs(prop.position_km[0, 0], prop.velocity_km_s[0, 0], o)
    geometric = prop.position_km[0, 0] - o
    arcsec = np.pi / 180 / 3600
    err = angular_separation(ours, ref) / arcsec
    shift = angular_separation(geometric, ref) / arcsec
    print(f"{catalog_name}: apparent vs geometric {shift:.2f} arcsec, "
          f"first-order formula vs reference {err * 1000:.3f} mas, light time {tau:.4f} s")
    # residual ~0.4 mas for Molniya: SGP4's deep-space velocity is not exactly the time
    # derivative of its position (~5e-4 km/s), which the first-order formula inherits
    assert err < 1e-3
