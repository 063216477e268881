"""Catalog providers behind one interface, the VizieR conversion and the answer cache
(issue 3). No test goes online: astroquery is optional and absent from the test environment."""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from astropy.table import MaskedColumn, Table

from algorithms.catalog import (
    AnswerCache,
    CachedProvider,
    CatalogError,
    CatalogQuery,
    LocalCatalog,
    LocalProvider,
    NoCachedAnswer,
    OnlineProvider,
    VizierProvider,
    answer_table,
    query_hash,
    select_answer,
    vizier_to_catalog,
    write_catalog,
)
from pipelines.cli import main


def _catalog(n=2000, seed=3):
    rng = np.random.default_rng(seed)
    return pd.DataFrame({
        "star_id": np.arange(n, dtype=np.int64) + 10,
        "ra_deg": rng.uniform(15.0, 19.0, n), "dec_deg": rng.uniform(28.5, 32.5, n),
        "mag": rng.uniform(6.0, 13.0, n).astype(np.float32),
        "pm_ra_cosdec_mas_yr": rng.normal(0, 50, n).astype(np.float32),
        "pm_dec_mas_yr": rng.normal(0, 50, n).astype(np.float32),
        "epoch_jyear": 2000.0, "catalog": "test"})


class Fake(OnlineProvider):
    id = "fake:cat"

    def __init__(self, rows):
        self.rows = rows
        self.calls = 0

    def fetch(self, query):
        self.calls += 1
        return self.rows


def test_a_query_is_a_box_or_a_cone():
    assert CatalogQuery(17.0, 30.0, width_deg=2.0, height_deg=1.0).shape == "box"
    assert CatalogQuery(377.0, 30.0, radius_deg=1.0).ra_deg == 17.0
    for bad in ({}, {"width_deg": 1.0, "height_deg": 1.0, "radius_deg": 1.0},
                {"radius_deg": -1.0}, {"width_deg": 1.0}):
        with pytest.raises(ValueError):
            CatalogQuery(17.0, 30.0, **bad)
    with pytest.raises(ValueError, match="outside"):
        CatalogQuery(17.0, 91.0, radius_deg=1.0)


def test_the_query_hash_covers_provider_region_and_magnitudes_not_the_epoch():
    q = CatalogQuery(17.0, 30.0, width_deg=2.0, height_deg=1.5, mag_max=12.0,
                     epoch_jyear=2012.8)
    key = query_hash("vizier:I/259/tyc2", q)
    assert len(key) == 16 and int(key, 16) >= 0
    assert query_hash("vizier:I/259/tyc2", CatalogQuery(
        17.0, 30.0, width_deg=2.0, height_deg=1.5, mag_max=12.0, epoch_jyear=2020.0)) == key
    others = [query_hash("vizier:I/322A/out", q),
              query_hash("vizier:I/259/tyc2", CatalogQuery(17.0, 30.0, width_deg=2.0,
                                                           height_deg=1.5, mag_max=11.0)),
              query_hash("vizier:I/259/tyc2", CatalogQuery(17.0, 30.1, width_deg=2.0,
                                                           height_deg=1.5, mag_max=12.0)),
              query_hash("vizier:I/259/tyc2", CatalogQuery(17.0, 30.0, radius_deg=1.0,
                                                           mag_max=12.0))]
    assert key not in others and len(set(others)) == 4


def test_local_provider_answers_like_the_local_catalog(tmp_path):
    path = write_catalog(_catalog(), tmp_path / "cat.parquet", max_rows_per_group=100)
    q = CatalogQuery(17.0, 30.5, width_deg=1.7, height_deg=1.1, mag_min=9, mag_max=12,
                     epoch_jyear=2012.8)
    with LocalProvider(path) as prov, LocalCatalog(path) as cat:
        assert prov.id == "local:cat.parquet"
        got = prov.query(q)
        want = cat.query_box(17.0, 30.5, 1.7, 1.1, mag_min=9, mag_max=12, epoch_jyear=2012.8)
        pd.testing.assert_frame_equal(got, want)
        cone = prov.query(CatalogQuery(17.0, 30.5, radius_deg=0.5, epoch_jyear=2012.8))
        assert len(cone) == len(cat.query_cone(17.0, 30.5, 0.5, epoch_jyear=2012.8)) > 0


def test_select_answer_moves_stars_then_selects_like_the_local_catalog(tmp_path):
    rows = _catalog()
    path = write_catalog(rows, tmp_path / "cat.parquet")
    q = CatalogQuery(17.0, 30.5, width_deg=1.7, height_deg=1.1, mag_min=9, mag_max=12,
                     epoch_jyear=2012.8)
    with LocalCatalog(path) as cat:
        want = cat.query_box(17.0, 30.5, 1.7, 1.1, mag_min=9, mag_max=12, epoch_jyear=2012.8)
    got = select_answer(rows.sample(frac=1.0, random_state=1), q)
    pd.testing.assert_frame_equal(got.reset_index(drop=True), want, check_dtype=False)
    assert (got.epoch_jyear == 2012.8).all()


def test_an_online_provider_answer_lacking_a_column_is_refused():
    with pytest.raises(CatalogError, match="catalog answer: missing column 'mag'"):
        Fake(_catalog().drop(columns="mag")).query(CatalogQuery(17, 30, radius_deg=1))


def test_the_cache_serves_what_it_stored_and_misses_offline():
    store = {}
    cache = AnswerCache(store.get, store.__setitem__)
    fake = Fake(_catalog())
    q = CatalogQuery(17.0, 30.5, width_deg=1.7, height_deg=1.1, mag_max=12, epoch_jyear=2012.8)
    online = CachedProvider(fake, cache, "R1", offline=False)
    first = online.query(q)
    assert fake.calls == 1 and online.last_from_cache is False and "R1" in store
    assert set(store["R1"].query_hash) == {query_hash("fake:cat", q)}
    offline = CachedProvider(Fake(None), cache, "R1", offline=True)
    pd.testing.assert_frame_equal(offline.query(q), first)
    assert offline.last_from_cache is True
    with pytest.raises(NoCachedAnswer, match="region R2: no cached answer of fake:cat"):
        CachedProvider(fake, cache, "R2").query(q)
    with pytest.raises(PermissionError):
        AnswerCache(store.get).put("R1", "k", "fake:cat", q, _catalog())


def test_answer_rows_keep_catalog_epoch_and_an_empty_answer_is_one_null_row():
    q = CatalogQuery(17.0, 30.5, radius_deg=1.0)
    when = pd.Timestamp("2026-01-01T00:00:00", tz="UTC")
    rows = answer_table("abc", "fake:cat", q, _catalog(5), when)
    assert len(rows) == 5 and set(rows.n_stars) == {5} and set(rows.epoch_jyear) == {2000.0}
    empty = answer_table("abc", "fake:cat", q, _catalog(0), when)
    assert len(empty) == 1 and empty.star_id.isna().all() and empty.n_stars.iloc[0] == 0
    cache = AnswerCache(lambda region: empty)
    got = cache.get("R", "abc")
    assert got is not None and len(got) == 0


# --- VizieR -----------------------------------------------------------------------------------

def _masked(values, mask, dtype=float):
    return MaskedColumn(np.asarray(values, dtype=dtype), mask=mask)


def test_tycho2_answers_map_to_the_catalog_columns():
    t = Table({"TYC1": [2301, 2301], "TYC2": [1234, 55], "TYC3": [1, 2],
               "RAmdeg": _masked([16.9, 0.0], [False, True]),
               "DEmdeg": _masked([30.5, 0.0], [False, True]),
               "pmRA": _masked([12.5, 0.0], [False, True]),
               "pmDE": _masked([-3.0, 0.0], [False, True]),
               "BTmag": _masked([11.2, 10.0], [False, False]),
               "VTmag": _masked([0.0, 9.9], [True, False])})
    df = vizier_to_catalog(t, "tycho2")
    assert len(df) == 1  # the star without a mean position is left out
    row = df.iloc[0]
    assert row.star_id == 2301 * 1_000_000 + 1234 * 10 + 1
    assert (row.ra_deg, row.dec_deg, row.epoch_jyear) == (16.9, 30.5, 2000.0)
    assert row.mag == pytest.approx(11.2)  # BT where VT is blank
    assert row.pm_ra_cosdec_mas_yr == pytest.approx(12.5) and row.catalog == "tycho2"


def test_ucac4_and_gaia_answers_map_to_the_catalog_columns():
    t = Table({"UCAC4": ["603-008282", "603-000001"], "RAJ2000": [16.9, 17.0],
               "DEJ2000": [30.5, 30.6], "pmRA": _masked([1.0, 0.0], [False, True]),
               "pmDE": _masked([2.0, 0.0], [False, True]), "f.mag": _masked([11.0, 0], [0, 1]),
               "a.mag": [11.3, 10.7]})
    df = vizier_to_catalog(t, "ucac4")
    assert df.star_id.tolist() == [603_000_001, 603_008_282]
    assert df.mag.tolist() == pytest.approx([10.7, 11.0])
    assert np.isnan(df.pm_ra_cosdec_mas_yr.iloc[0]) and df.epoch_jyear.iloc[0] == 2000.0
    g = Table({"Source": np.array([1234567890123456789], dtype=np.int64), "RA_ICRS": [16.9],
               "DE_ICRS": [30.5], "pmRA": [5.0], "pmDE": [-5.0], "Gmag": [10.1]})
    df = vizier_to_catalog(g, "gaia-dr3")
    assert df.star_id.iloc[0] == 1234567890123456789 and df.epoch_jyear.iloc[0] == 2016.0
    assert vizier_to_catalog(None, "gaia-dr3").empty


def test_without_astroquery_the_message_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "astroquery", None)
    monkeypatch.setitem(sys.modules, "astroquery.vizier", None)
    prov = VizierProvider("ucac4")
    assert prov.id == "vizier:I/322A/out"
    with pytest.raises(ImportError, match=r"pip install astroquery"):
        prov.fetch(CatalogQuery(17.0, 30.5, radius_deg=1.0))
    with pytest.raises(ValueError, match="unknown VizieR catalog"):
        VizierProvider("usno-b1")


def test_catalog_fetch_command_without_astroquery(monkeypatch, capsys, archive):
    monkeypatch.setitem(sys.modules, "astroquery", None)
    monkeypatch.setitem(sys.modules, "astroquery.vizier", None)
    assert main(["--archive", str(archive.root), "catalog", "fetch", "2012-10-22"]) == 2
    assert "pip install astroquery" in capsys.readouterr().err


# --- bad local catalogs -----------------------------------------------------------------------

def test_nan_coordinates_in_the_rows_read_are_refused_naming_file_column_and_row(tmp_path):
    cat = _catalog(50)
    cat.loc[7, "dec_deg"] = np.nan
    path = tmp_path / "plain.parquet"
    pq.write_table(pa.Table.from_pandas(cat, preserve_index=False), path)
    with LocalCatalog(path) as lc, pytest.raises(
            CatalogError, match=r"plain\.parquet: column 'dec_deg' has NaN.*first at row 7, "
                                r"star_id 17"):
        lc.query_box(17.0, 30.5, 4.0, 4.0)
    cat.loc[7, "dec_deg"] = 95.0
    pq.write_table(pa.Table.from_pandas(cat, preserve_index=False), path)
    with LocalCatalog(path) as lc, pytest.raises(CatalogError, match="outside"):
        lc.query_cone(17.0, 30.5, 3.0)
