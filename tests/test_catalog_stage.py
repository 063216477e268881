"""The catalog stage (issue 3, Sec. 4.2): reference stars per sky region of a night."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from astropy.time import Time

from algorithms.catalog import (
    CatalogConfig,
    CatalogError,
    CatalogQuery,
    LocalCatalog,
    OnlineProvider,
    RegionPlan,
    VizierProvider,
    fetch_answers,
    region_id_from_pointing,
    regions_from_frames,
    select_reference_stars,
    write_catalog,
)
from geometry import Camera, Station, star_unit_vectors_itrs
from pipelines.audit import audit_night
from pipelines.runner import run_stage
from schemas import RegionSpec, read_table, write_manifest
from stages.base import STAGES
from stages.catalog import CatalogStage


@pytest.fixture
def night(small_night_copy):
    return small_night_copy


def _regions(archive, night) -> pd.DataFrame:
    return read_table("catalog_regions",
                      archive.path("catalog_regions", night=night)).to_pandas()


def _stars(archive, night, region) -> pd.DataFrame:
    return read_table("reference_stars", archive.path("reference_stars", night=night,
                                                      region=region)).to_pandas()


def _edit_manifest(archive, night, **changes):
    manifest = dataclasses.replace(archive.manifest(night), **changes)
    write_manifest(archive.path("night_manifest", night=night), manifest)
    return manifest


def _truth_cameras(archive, night):
    manifest = archive.manifest(night)
    truth = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    for row in truth.itertuples(index=False):
        st = manifest.station(row.station)
        R = np.array([[getattr(row, f"r{i}{j}") for j in (1, 2, 3)] for i in (1, 2, 3)])
        cam = Camera(R, row.focal_px, st.camera.width_px, st.camera.height_px, row.xc_px,
                     row.yc_px)
        yield (row.region, Station(st.id, st.lat_deg, st.lon_deg, st.height_m),
               Time(row.t_mid.to_pydatetime(), scale="utc"), cam)


# --- end to end on the simulated night -------------------------------------------------------

def test_stage_is_discovered():
    assert STAGES["catalog"] is CatalogStage


def test_reference_stars_of_the_small_night_are_in_the_field(night):
    archive, name = night
    result = run_stage(CatalogStage(), archive, name)
    assert result.status == "ran"
    regions = _regions(archive, name)
    assert list(regions.region) == ["SAO54449"]
    row = regions.iloc[0]
    assert row.status == "ok" and pd.isna(row.reason)
    assert row.provider == "local:stars.parquet" and row.catalog_file == "stars.parquet"
    assert row.source == "manifest"
    # the night's epoch: mid schedule 2012-10-22T22:22:44 UTC
    assert row.epoch_jyear == pytest.approx(Time("2012-10-22T22:22:44", scale="utc").tt.jyear,
                                            abs=1e-6)
    stars = _stars(archive, name, "SAO54449")
    assert list(stars.columns) == ["star_id", "ra_deg", "dec_deg", "mag", "catalog",
                                   "epoch_jyear"]
    assert row.n_stars == len(stars) >= 30
    assert stars.mag.between(9.0, 12.0).all()
    assert stars.star_id.is_unique and stars.star_id.is_monotonic_increasing
    assert (stars.epoch_jyear == row.epoch_jyear).all()  # every simulated star has a motion
    assert set(stars.catalog) == {"skyrange-sim"}
    # no two kept stars closer than the crowding distance
    u = star_unit_vectors_itrs(stars.ra_deg.to_numpy(), stars.dec_deg.to_numpy(),
                               Time("2012-10-22T22:22:44", scale="utc"))
    cos = np.clip(u @ u.T, -1, 1)
    np.fill_diagonal(cos, -1)
    assert np.degrees(np.arccos(cos.max())) * 3600 > CatalogConfig().min_separation_arcsec
    # the truth cameras project most of them inside the image, and none far outside
    fractions, seen = [], np.zeros(len(stars), bool)
    for region, station, t, cam in _truth_cameras(archive, name):
        assert region == "SAO54449"
        x, y, front = cam.project(star_unit_vectors_itrs(
            stars.ra_deg.to_numpy(), stars.dec_deg.to_numpy(), t, location=station))
        assert front.all()
        inside = cam.in_image(x, y)
        fractions.append(inside.mean())
        seen |= inside
        r = np.hypot(x - cam.xc, y - cam.yc)
        assert r.max() < 1.6 * math.hypot(cam.width, cam.height) / 2
    assert np.mean(fractions) > 0.5
    assert seen.mean() > 0.75


def test_rerun_is_skipped_forced_rerun_is_identical_and_audit_agrees(night):
    archive, name = night
    first = run_stage(CatalogStage(), archive, name)
    hashes = {r.path: r.path.read_bytes() for r in first.outputs}
    assert run_stage(CatalogStage(), archive, name).status == "skipped"
    again = run_stage(CatalogStage(), archive, name, force=True)
    assert {r.path: r.path.read_bytes() for r in again.outputs} == hashes
    record = json.loads(archive.provenance_path(name, "catalog").read_text())
    assert record["params"]["provider"] == "local"
    assert record["params"]["mag_min"] == 9.0 and record["params"]["mag_max"] == 12.0
    assert "star_catalog" in {i["artifact"] for i in record["inputs"]}
    assert all(a.ok for a in audit_night(archive, name, "catalog"))


def test_parameters_change_the_answer_and_rerun(night):
    archive, name = night
    run_stage(CatalogStage(), archive, name)
    wide = run_stage(CatalogStage(CatalogConfig(mag_min=6.0, margin_px=300.0)), archive, name)
    assert wide.status == "ran"
    row = _regions(archive, name).iloc[0]
    assert row.mag_min == 6.0 and row.n_stars > 61 - 5


def test_a_region_with_too_few_stars_is_recorded_and_the_night_goes_on(night):
    archive, name = night
    manifest = archive.manifest(name)
    _edit_manifest(archive, name, regions=(*manifest.regions,
                                           RegionSpec("empty-sky", 200.0, -20.0)))
    run_stage(CatalogStage(), archive, name)
    regions = _regions(archive, name).set_index("region")
    assert regions.loc["SAO54449", "status"] == "ok"
    empty = regions.loc["empty-sky"]
    assert empty.status == "too_few_stars"
    assert "0 reference stars < min_stars 6" in empty.reason
    assert empty.width_deg == pytest.approx(1176 / 39886.11 * 180 / math.pi)  # the camera's
    assert not archive.path("reference_stars", night=name, region="empty-sky").exists()
    assert len(_stars(archive, name, "SAO54449")) > 30


def test_a_region_with_a_bad_size_is_refused_naming_it(night):
    archive, name = night
    _edit_manifest(archive, name, regions=(RegionSpec("bad", 16.9, 30.5, -1.0, 1.0),),
                   schedule=())
    with pytest.raises(ValueError, match="region bad of night.toml has width_deg -1.0"):
        run_stage(CatalogStage(), archive, name)


def test_min_stars_above_the_count_fails_the_region_with_the_counts(night):
    archive, name = night
    run_stage(CatalogStage(CatalogConfig(min_stars=1000)), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.status == "too_few_stars"
    assert f"{row.n_stars} reference stars < min_stars 1000" in row.reason
    assert f"{row.n_crowded} dropped for a neighbour" in row.reason


def _rewrite_catalog(archive, name, mutate):
    path = archive.path("star_catalog", night=name)
    table = pq.read_table(path)
    pq.write_table(mutate(table), path)
    return path


def test_nan_coordinates_are_refused_through_the_stage(night):
    archive, name = night

    def nan_ra(table):
        ra = table["ra_deg"].to_numpy().copy()
        ra[3] = np.nan
        return table.set_column(table.schema.get_field_index("ra_deg"), "ra_deg", pa.array(ra))

    _rewrite_catalog(archive, name, nan_ra)
    with pytest.raises(CatalogError, match=r"stars\.parquet: column 'ra_deg' has NaN") as err:
        run_stage(CatalogStage(), archive, name)
    assert "first at row 3" in str(err.value)


def test_a_missing_column_is_refused_through_the_stage(night):
    archive, name = night
    _rewrite_catalog(archive, name, lambda t: t.drop_columns(["dec_deg"]))
    with pytest.raises(CatalogError, match=r"stars\.parquet: missing column 'dec_deg'"):
        run_stage(CatalogStage(), archive, name)


def test_the_manifest_catalog_file_is_used(night):
    archive, name = night
    src = read_table("star_catalog", archive.path("star_catalog", night=name)).to_pandas()
    src["catalog"] = "extract"
    extract = archive.night_dir(name) / "catalogs" / "extract.parquet"
    extract.parent.mkdir()
    write_catalog(src, extract, max_rows_per_group=64)
    _edit_manifest(archive, name, catalog_file="catalogs/extract.parquet")
    run_stage(CatalogStage(), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.catalog_file == "catalogs/extract.parquet"
    assert row.provider == "local:catalogs/extract.parquet"
    assert len(row.catalog_sha256) == 64
    stars = _stars(archive, name, "SAO54449")
    assert set(stars.catalog) == {"extract"} and len(stars) == row.n_stars > 30


def test_a_missing_manifest_catalog_file_is_refused_naming_it(night):
    archive, name = night
    _edit_manifest(archive, name, catalog_file="nowhere.parquet")
    with pytest.raises(CatalogError, match=r"nowhere\.parquet: file not found"):
        run_stage(CatalogStage(), archive, name)


def test_regions_come_from_the_frames_when_the_manifest_has_none(night):
    archive, name = night
    _edit_manifest(archive, name, regions=(), schedule=())
    run_stage(CatalogStage(), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.region == "SAO54449" and row.source == "frames:REGION"  # REGION keyword
    assert abs(row.ra_deg - 16.91) < 0.1 and abs(row.dec_deg - 30.5) < 0.1
    assert row.epoch_jyear == pytest.approx(Time("2012-10-22T22:22:44", scale="utc").tt.jyear,
                                            abs=2e-6)
    assert row.status == "ok" and row.n_stars > 30


def test_frames_without_region_keyword_are_clustered_by_pointing():
    frames = pd.DataFrame({
        "ra_deg": [16.90, 16.95, 17.20, 100.0, 100.06, 359.99, 0.02],
        "dec_deg": [30.50, 30.45, 30.50, -10.0, -10.02, 5.0, 5.01],
        "region": [None, None, None, None, None, None, "KW"],
    })
    found = regions_from_frames(frames, link_deg=0.3).set_index("region")
    assert sorted(found.index) == ["KW", "ra017.02n30.48", "ra100.03s10.01", "ra359.99n05.00"]
    assert found.loc["ra017.02n30.48", "n_frames"] == 3  # 16.90 - 16.95 - 17.20: a chain
    assert found.loc["ra359.99n05.00", "source"] == "frames:pointing"
    assert found.loc["KW", "source"] == "frames:REGION"
    assert region_id_from_pointing(-0.5, -0.25) == "ra359.50s00.25"


# --- crowding ---------------------------------------------------------------------------------

class _Table(OnlineProvider):
    """An online provider serving a fixed table (the same rows for every query)."""

    id = "fake:table"

    def __init__(self, rows: pd.DataFrame):
        self.rows = rows
        self.calls = 0

    def fetch(self, query):
        self.calls += 1
        return self.rows


def _star_rows(ra, dec, mag):
    n = len(ra)
    return pd.DataFrame({"star_id": np.arange(1, n + 1), "ra_deg": ra, "dec_deg": dec,
                         "mag": np.asarray(mag, np.float32),
                         "pm_ra_cosdec_mas_yr": np.full(n, np.nan, np.float32),
                         "pm_dec_mas_yr": np.full(n, np.nan, np.float32),
                         "epoch_jyear": 2000.0, "catalog": "t"})


def test_crowded_stars_and_stars_beside_a_bright_one_are_dropped():
    d = 1.0 / 3600.0  # 1 arcsec
    rows = _star_rows(ra=[10.0, 10.0 + 20 * d / math.cos(math.radians(20)), 10.3, 10.3, 9.8,
                          9.5, 11.5],
                      dec=[20.0, 20.0, 20.2, 20.2 + 40 * d, 19.9, 20.1, 20.0],
                      mag=[10.0, 11.0, 10.5, 7.0, 12.5, 9.5, 10.0])
    plan = RegionPlan("r", "manifest", 10.0, 20.0, 1.0, 1.0, 1.2, 1.2, 2000.0)
    paper = CatalogConfig(fill_min_stars=0)
    stars, counts = select_reference_stars(_Table(rows), plan, paper)
    # 1 and 2: a pair 20" apart; 3 is 40" from the mag-7 star 4 (too bright to keep);
    # 5 too faint; 7 outside the box; 6 is kept
    assert list(stars.star_id) == [6]
    assert counts == {"n_queried": 4, "n_crowded": 3, "n_stars": 1}
    stars, counts = select_reference_stars(_Table(rows), plan, dataclasses.replace(
        paper, min_separation_arcsec=0.0))
    assert list(stars.star_id) == [1, 2, 3, 6]


def test_a_region_left_with_few_stars_by_the_papers_range_takes_its_bright_stars_too():
    rows = _star_rows(ra=[10.0, 10.2, 9.8, 10.1], dec=[20.0, 20.1, 19.9, 19.8],
                      mag=[10.0, 7.5, 4.0, 12.5])
    plan = RegionPlan("r", "manifest", 10.0, 20.0, 1.0, 1.0, 1.2, 1.2, 2000.0)
    stars, _ = select_reference_stars(_Table(rows), plan, CatalogConfig(fill_min_stars=3))
    assert list(stars.star_id) == [1, 2, 3]  # the mag 12.5 one is still too faint
    stars, _ = select_reference_stars(_Table(rows), plan, CatalogConfig(fill_min_stars=1))
    assert list(stars.star_id) == [1]


# --- the online provider: cached answers only ------------------------------------------------

class _FakeOnline(OnlineProvider):
    """Serves a local catalog file's rows, at its epoch, as an online service would."""

    id = "vizier:I/259/tyc2"  # what the stage's VizierProvider(tycho2) is called

    def __init__(self, path, empty=False):
        self.catalog = LocalCatalog(path)
        self.empty = empty
        self.queries: list[CatalogQuery] = []

    def fetch(self, query):
        self.queries.append(query)
        if self.empty:
            return self.catalog.query_cone(0.0, -89.0, 0.1).iloc[:0]
        return self.catalog.query_cone(query.ra_deg, query.dec_deg,
                                       query.enclosing_radius_deg + self.fetch_margin_deg)


@pytest.fixture
def no_network(monkeypatch):
    def refuse(self, query):
        raise AssertionError("the stage went online")

    monkeypatch.setattr(VizierProvider, "fetch", refuse)


def test_vizier_without_a_cached_answer_records_the_region_and_never_goes_online(
        night, no_network):
    archive, name = night
    run_stage(CatalogStage(CatalogConfig(provider="vizier")), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.status == "no_cached_answer" and row.provider == "vizier:I/259/tyc2"
    assert row.query_hash in row.reason
    assert "`skyrange catalog fetch 2012-10-22 --vizier-catalog tycho2`" in row.reason
    run_stage(CatalogStage(CatalogConfig(provider="vizier", vizier_catalog="ucac4",
                                         mag_max=11.5)), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.provider == "vizier:I/322A/out"
    assert "fetch 2012-10-22 --vizier-catalog ucac4 --mag-max 11.5`" in row.reason
    assert not archive.find("reference_stars", night=name)


def test_cached_answers_make_reprocessing_offline(night, no_network):
    archive, name = night
    fake = _FakeOnline(archive.path("star_catalog", night=name))
    config = CatalogConfig(provider="vizier")
    fetched = fetch_answers(archive, name, config, provider=fake)
    assert list(fetched.cached) == [False] and len(fake.queries) == 1
    cache_file = archive.path("catalog_answer", night=name, region="SAO54449")
    assert cache_file.is_file()
    again = fetch_answers(archive, name, config, provider=fake)
    assert list(again.cached) == [True] and len(fake.queries) == 1  # not asked twice
    assert again.query_hash.tolist() == fetched.query_hash.tolist()

    run_stage(CatalogStage(config), archive, name)  # VizierProvider.fetch refuses: offline
    row = _regions(archive, name).iloc[0]
    assert row.status == "ok" and row.query_hash == fetched.query_hash.iloc[0]
    online = _stars(archive, name, "SAO54449")
    record = json.loads(archive.provenance_path(name, "catalog").read_text())
    assert "catalog_answer" in {i["artifact"] for i in record["inputs"]}
    assert record["params"]["provider"] == "vizier"
    # the same stars as the local file gives: the cache keeps the catalog epoch and proper
    # motions, and the stage moves them to the night's epoch after the cache
    run_stage(CatalogStage(), archive, name)
    local = _stars(archive, name, "SAO54449")
    pd.testing.assert_frame_equal(online, local)


def test_an_empty_answer_is_cached_too(night, no_network):
    archive, name = night
    fake = _FakeOnline(archive.path("star_catalog", night=name), empty=True)
    config = CatalogConfig(provider="vizier")
    assert fetch_answers(archive, name, config, provider=fake).n_stars.tolist() == [0]
    assert fetch_answers(archive, name, config, provider=fake).cached.tolist() == [True]
    assert len(fake.queries) == 1
    run_stage(CatalogStage(config), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.status == "too_few_stars" and row.n_stars == 0


def test_other_query_parameters_are_another_cached_answer(night):
    archive, name = night
    fake = _FakeOnline(archive.path("star_catalog", night=name))
    a = fetch_answers(archive, name, CatalogConfig(provider="vizier"), provider=fake)
    b = fetch_answers(archive, name, CatalogConfig(provider="vizier", mag_max=11.0),
                      provider=fake)
    assert a.query_hash.iloc[0] != b.query_hash.iloc[0] and len(fake.queries) == 2
    cache = read_table("catalog_answer", archive.path("catalog_answer", night=name,
                                                      region="SAO54449")).to_pandas()
    assert set(cache.query_hash) == {a.query_hash.iloc[0], b.query_hash.iloc[0]}
    refreshed = fetch_answers(archive, name, CatalogConfig(provider="vizier"), provider=fake,
                              refresh=True)
    assert list(refreshed.cached) == [False] and len(fake.queries) == 3
    cache = read_table("catalog_answer", archive.path("catalog_answer", night=name,
                                                      region="SAO54449")).to_pandas()
    assert set(cache.query_hash) == {a.query_hash.iloc[0], b.query_hash.iloc[0]}


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="provider must be one of local, vizier"):
        CatalogConfig(provider="usno")
    with pytest.raises(ValueError, match="vizier_catalog must be one of"):
        CatalogConfig(vizier_catalog="hipparcos")
    with pytest.raises(ValueError, match="mag_min <= mag_max"):
        CatalogConfig(mag_min=12.0, mag_max=9.0)


def test_catalog_fetch_command_caches_what_the_stage_then_reads(night, monkeypatch, capsys):
    from pipelines.cli import main

    archive, name = night
    fake = _FakeOnline(archive.path("star_catalog", night=name))
    monkeypatch.setattr(VizierProvider, "fetch", lambda self, query: fake.fetch(query))
    args = ["--archive", str(archive.root), "catalog", "fetch", name, "--mag-max", "11.5"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert f"{name} SAO54449: " in out and "(fetched)" in out
    assert "--set mag_max=11.5" in out
    assert main(args) == 0 and "(already cached)" in capsys.readouterr().out
    assert len(fake.queries) == 1
    monkeypatch.setattr(VizierProvider, "fetch", lambda self, query: 1 / 0)  # offline now
    run_stage(CatalogStage(CatalogConfig(provider="vizier", mag_max=11.5)), archive, name)
    row = _regions(archive, name).iloc[0]
    assert row.status == "ok" and _stars(archive, name, "SAO54449").mag.max() <= 11.5
