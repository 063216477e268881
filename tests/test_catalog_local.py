"""The local star catalog: banded Parquet layout, region queries, proper motion, crowding."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from algorithms.catalog import (
    COLUMNS,
    CatalogError,
    LocalCatalog,
    apply_proper_motion,
    band_layout,
    crowded_mask,
    drop_crowded,
    in_box,
    write_catalog,
)

N_STARS = 200_000
ROWS_PER_GROUP = 400


def synthetic_catalog(n: int = N_STARS, seed: int = 3) -> pd.DataFrame:
    """Stars uniform on the sphere, magnitudes 5-15, proper motions with some missing."""
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({
        "star_id": rng.permutation(n).astype(np.int64) * 7 + 1,
        "ra_deg": rng.uniform(0.0, 360.0, n),
        "dec_deg": np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, n))),
        "mag": rng.uniform(5.0, 15.0, n).astype(np.float32),
        "pm_ra_cosdec_mas_yr": rng.normal(0.0, 20.0, n).astype(np.float32),
        "pm_dec_mas_yr": rng.normal(0.0, 20.0, n).astype(np.float32),
        "epoch_jyear": 2000.0,
        "catalog": "synthetic",
    })
    df.loc[::9, ["pm_ra_cosdec_mas_yr", "pm_dec_mas_yr"]] = np.nan
    return df


@pytest.fixture(scope="module")
def stars() -> pd.DataFrame:
    return synthetic_catalog()


@pytest.fixture(scope="module")
def catalog(stars, tmp_path_factory):
    path = tmp_path_factory.mktemp("catalog") / "stars.parquet"
    write_catalog(stars, path, band_deg=1.0, max_rows_per_group=ROWS_PER_GROUP)
    with LocalCatalog(path) as cat:
        yield cat


def brute_force_box(df, ra, dec, width, height):
    keep = in_box(df["ra_deg"], df["dec_deg"], ra, dec, width, height)
    return df.loc[keep].sort_values("star_id").reset_index(drop=True)


def overlapping_groups(cat, plan):
    """Row groups whose dec/RA statistics overlap the plan's ranges, computed independently."""
    s = cat.row_group_stats
    out = []
    for g, row in s.iterrows():
        if row.dec_deg_max < plan.dec_range[0] or row.dec_deg_min > plan.dec_range[1]:
            continue
        if any(row.ra_deg_max >= lo and row.ra_deg_min <= hi for lo, hi in plan.ra_ranges):
            out.append(int(g))
    return tuple(out)


def test_box_query_returns_exactly_the_stars_in_the_box(catalog, stars):
    got = catalog.query_box(120.0, -20.0, 3.0, 2.0)
    want = brute_force_box(stars, 120.0, -20.0, 3.0, 2.0)
    assert len(want) > 10
    pd.testing.assert_frame_equal(got[list(COLUMNS)].astype(want.dtypes.to_dict()),
                                  want[list(COLUMNS)], check_dtype=False)
    assert got["star_id"].is_monotonic_increasing


def test_query_result_has_the_catalog_dtypes(catalog):
    got = catalog.query_box(10.0, 10.0, 2.0, 2.0)
    assert list(got.columns) == list(COLUMNS)
    assert got["star_id"].dtype == np.int64 and got["ra_deg"].dtype == np.float64
    assert got["mag"].dtype == np.float32 and got["pm_dec_mas_yr"].dtype == np.float32


def test_row_groups_are_aligned_to_declination_bands(catalog):
    s = catalog.row_group_stats
    assert (s["num_rows"] <= ROWS_PER_GROUP).all()
    band_lo = np.floor(s["dec_deg_min"] + 90)
    band_hi = np.minimum(np.floor(s["dec_deg_max"] + 90), 179)  # dec +90 sits in the last band
    assert (band_lo == band_hi).all()
    # RA is sorted within a band: consecutive groups of a band do not overlap in RA
    band = np.floor(s["dec_deg_min"] + 90).to_numpy()
    same = band[1:] == band[:-1]
    assert (s["ra_deg_min"].to_numpy()[1:][same] >= s["ra_deg_max"].to_numpy()[:-1][same]).all()


def test_query_reads_only_the_overlapping_row_groups(catalog, monkeypatch):
    read = []
    original = pq.ParquetFile.read_row_groups

    def spy(self, row_groups, *args, **kwargs):
        read.extend(row_groups)
        return original(self, row_groups, *args, **kwargs)

    monkeypatch.setattr(pq.ParquetFile, "read_row_groups", spy)
    plan = catalog.plan_box(200.0, 45.0, 2.0, 2.0)
    got = catalog.query_box(200.0, 45.0, 2.0, 2.0)
    assert tuple(read) == plan.row_groups == got.attrs["row_groups"]
    assert plan.row_groups == overlapping_groups(catalog, plan)
    assert 0 < len(read) <= 12 < catalog.num_row_groups // 10
    print(f"\nread {len(read)} of {catalog.num_row_groups} row groups")


def test_box_query_wraps_around_ra_zero(catalog, stars):
    plan = catalog.plan_box(0.3, 5.0, 2.0, 2.0)
    assert len(plan.ra_ranges) == 2
    got = catalog.query_box(0.3, 5.0, 2.0, 2.0)
    want = brute_force_box(stars, 0.3, 5.0, 2.0, 2.0)
    assert got["star_id"].tolist() == want["star_id"].tolist()
    assert (got["ra_deg"] > 358).any() and (got["ra_deg"] < 2).any()
    # the same box named by RA 360.3 is the same box
    assert catalog.query_box(360.3, 5.0, 2.0, 2.0)["star_id"].tolist() == want["star_id"].tolist()


def test_box_near_the_pole_widens_in_ra(catalog, stars):
    plan = catalog.plan_box(45.0, 80.0, 2.0, 2.0)
    (lo, hi), = plan.ra_ranges
    assert (hi - lo) / 2 == pytest.approx(1.0 / math.cos(math.radians(81.0)))
    got = catalog.query_box(45.0, 80.0, 2.0, 2.0)
    want = brute_force_box(stars, 45.0, 80.0, 2.0, 2.0)
    assert got["star_id"].tolist() == want["star_id"].tolist()
    assert (np.abs(got["ra_deg"] - 45.0) > 3.0).any()  # wider than 2 deg in RA at dec ~81


def test_box_reaching_the_pole_spans_all_ra(catalog, stars):
    plan = catalog.plan_box(10.0, 89.5, 2.0, 2.0)
    assert plan.ra_ranges == ((0.0, 360.0),) and plan.dec_range[1] == 90.0
    got = catalog.query_box(10.0, 89.5, 2.0, 2.0)
    assert got["star_id"].tolist() == brute_force_box(stars, 10.0, 89.5, 2.0, 2.0)[
        "star_id"].tolist()


def test_cone_query_returns_the_stars_within_the_radius(catalog, stars):
    ra0, dec0, r = 359.5, -60.0, 1.5
    got = catalog.query_cone(ra0, dec0, r)
    sep = np.degrees(np.arccos(np.clip(
        np.sin(np.radians(dec0)) * np.sin(np.radians(stars["dec_deg"]))
        + np.cos(np.radians(dec0)) * np.cos(np.radians(stars["dec_deg"]))
        * np.cos(np.radians(stars["ra_deg"] - ra0)), -1, 1)))
    want = sorted(stars.loc[sep <= r, "star_id"])
    assert len(want) > 10 and got["star_id"].tolist() == want


def test_magnitude_limits_are_inclusive(catalog, stars):
    got = catalog.query_box(250.0, 0.0, 4.0, 4.0, mag_min=9.0, mag_max=12.0)
    assert got["mag"].between(9.0, 12.0).all()
    want = brute_force_box(stars, 250.0, 0.0, 4.0, 4.0)
    assert len(got) == want["mag"].between(9.0, 12.0).sum() > 0


def test_epoch_moves_stars_with_proper_motion(tmp_path):
    df = pd.DataFrame({"star_id": [1, 2], "ra_deg": [100.0, 100.001], "dec_deg": [20.0, 20.0],
                       "mag": [10.0, 11.0], "pm_ra_cosdec_mas_yr": [0.0, np.nan],
                       "pm_dec_mas_yr": [1000.0, np.nan], "epoch_jyear": [2000.0, 2000.0],
                       "catalog": ["t", "t"]})
    write_catalog(df, tmp_path / "pm.parquet")
    got = LocalCatalog(tmp_path / "pm.parquet").query_cone(100.0, 20.0, 0.1, epoch_jyear=2012.0)
    # 1 arcsec/yr for 12 years: 12 arcsec north; the star without proper motion stays
    assert (got["dec_deg"][0] - 20.0) * 3600 == pytest.approx(12.0, abs=1e-6)
    assert got["epoch_jyear"].tolist() == [2012.0, 2000.0]
    assert got["dec_deg"][1] == 20.0


# ERFA notes a star at 1 Mpc as "distance overridden" and 2030 as a "dubious year" (leap seconds)
@pytest.mark.filterwarnings("ignore::erfa.ErfaWarning")
def test_proper_motion_agrees_with_astropy_space_motion():
    import astropy.units as u
    from astropy.coordinates import SkyCoord
    from astropy.time import Time

    ra = np.array([10.0, 200.0, 300.0])
    dec = np.array([-30.0, 60.0, 89.9])
    pmr, pmd = np.array([500.0, -120.0, 3000.0]), np.array([-800.0, 40.0, 1000.0])
    c = SkyCoord(ra * u.deg, dec * u.deg, pm_ra_cosdec=pmr * u.mas / u.yr,
                 pm_dec=pmd * u.mas / u.yr, distance=1e6 * u.pc, radial_velocity=0 * u.km / u.s,
                 obstime=Time(2000.0, format="jyear"))
    moved = c.apply_space_motion(new_obstime=Time(2030.0, format="jyear"))
    ra2, dec2 = apply_proper_motion(ra, dec, pmr, pmd, 30.0)
    sep = SkyCoord(ra2 * u.deg, dec2 * u.deg).separation(
        SkyCoord(moved.ra, moved.dec)).to_value(u.mas)
    assert sep.max() < 1.0


def test_missing_column_is_refused_naming_file_and_column(tmp_path, stars):
    path = tmp_path / "bad.parquet"
    with pytest.raises(CatalogError, match=r"bad\.parquet: missing column 'dec_deg'"):
        write_catalog(stars.drop(columns="dec_deg"), path)
    assert not path.exists()


def test_nan_coordinate_is_refused_naming_file_and_column(tmp_path, stars):
    bad = stars.head(10).copy()
    bad.loc[4, "ra_deg"] = np.nan
    with pytest.raises(CatalogError, match=r"bad\.parquet: column 'ra_deg' has 1 .*NaN.* row 4"):
        write_catalog(bad, tmp_path / "bad.parquet")


def test_duplicate_star_ids_are_refused(tmp_path, stars):
    bad = stars.head(10).copy()
    bad.loc[3, "star_id"] = bad.loc[7, "star_id"]
    with pytest.raises(CatalogError, match="duplicate"):
        write_catalog(bad, tmp_path / "bad.parquet")


def test_reading_a_file_without_a_column_names_it(tmp_path, stars):
    path = tmp_path / "other.parquet"
    stars.drop(columns="mag").to_parquet(path)
    with pytest.raises(CatalogError, match=r"other\.parquet: missing column 'mag'"):
        LocalCatalog(path)


def test_writing_is_deterministic_and_independent_of_row_order(tmp_path, stars):
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    write_catalog(stars, a, max_rows_per_group=ROWS_PER_GROUP)
    write_catalog(stars.sample(frac=1.0, random_state=1), b, max_rows_per_group=ROWS_PER_GROUP)
    assert a.read_bytes() == b.read_bytes()


def test_empty_result_keeps_the_columns(catalog):
    got = catalog.query_box(10.0, 10.0, 1e-6, 1e-6)
    assert got.empty and list(got.columns) == list(COLUMNS)


def test_drop_crowded_removes_both_members_of_a_close_pair():
    df = pd.DataFrame({"ra_deg": [10.0, 10.0 + 5 / 3600, 10.2, 359.99999, 0.00001],
                       "dec_deg": [0.0, 0.0, 0.0, 45.0, 45.0]})
    kept = drop_crowded(df, min_sep_arcsec=10.0)
    assert kept.index.tolist() == [2]  # the pair across RA 0 counts as close too
    assert crowded_mask(df["ra_deg"], df["dec_deg"], 1.0).tolist() == [False, False, False,
                                                                       True, True]


def test_band_layout_orders_like_lexsort_even_with_ties():
    rng = np.random.default_rng(5)
    ra = rng.integers(0, 4, 2000).astype(float) * 90.0   # many equal RAs
    dec = rng.uniform(-90.0, 90.0, 2000)
    dec[::7] = 90.0                                        # the pole sits in the last band
    ids = rng.permutation(2000)
    order, bounds = band_layout(ra, dec, ids, band_deg=1.0, max_rows_per_group=5)
    band = np.minimum(np.floor(dec + 90.0), 179)
    assert np.array_equal(order, np.lexsort((ids, ra, band)))
    sizes = np.diff(bounds)
    assert bounds[0] == 0 and bounds[-1] == 2000 and (sizes >= 1).all() and (sizes <= 5).all()
    sorted_band = band[order]
    assert all(len(set(sorted_band[a:b])) == 1
               for a, b in zip(bounds[:-1], bounds[1:], strict=True))
