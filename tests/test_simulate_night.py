"""A simulated night is a night like any other: contract-valid, deterministic, documented."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pandas as pd
import pytest
from astropy.time import Time

from pipelines.cli import main
from pipelines.simulate import PassSpec, get_scenario, simulate_night
from pipelines.simulate.elements import element_set_through
from pipelines.simulate.plan import NightPlan
from schemas import Archive, read_raw_frame, read_table


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_every_frame_passes_the_raw_frame_reader(small_night):
    archive, night = small_night
    refs = archive.find("raw_frame", night=night)
    assert len(refs) == 20
    for ref in refs:
        image, header = read_raw_frame(ref.path)
        assert image.dtype == np.uint8 and image.shape == (784, 1176)
        assert header.station == ref["station"] and header.frame_id == ref["frame"]
        assert header.time_source == "SIM"


def test_same_seed_gives_byte_identical_files(small_night, tmp_path):
    archive, night = small_night
    again = Archive(tmp_path / "again")
    simulate_night(again, get_scenario("small"), seed=1, workers=1)
    assert _files(again.root) == _files(archive.root)


def test_another_seed_gives_another_night(tmp_path):
    sc = get_scenario("small").with_(max_pairs=1)
    a, b = Archive(tmp_path / "a"), Archive(tmp_path / "b")
    simulate_night(a, sc, seed=1, workers=1)
    simulate_night(b, sc, seed=2, workers=1)
    fa, fb = _files(a.root), _files(b.root)
    assert fa.keys() == fb.keys()
    assert fa["2012-10-22/raw/feleacu/feleacu-00000.fits"] != (
        fb["2012-10-22/raw/feleacu/feleacu-00000.fits"])


def test_manifest_describes_the_stations_regions_and_schedule(small_night):
    archive, night = small_night
    m = archive.manifest(night)
    assert [s.id for s in m.stations] == ["feleacu", "marisel"]
    assert m.left.camera.focal_px == pytest.approx(79772.22 / 2)
    assert [r.id for r in m.regions] == ["SAO54449"]
    assert m.description.startswith("simulated")
    assert m.tle_file == "tle.txt" and m.catalog_file == "stars.parquet"


def test_catalog_file_stops_at_magnitude_12_while_images_go_deeper(small_night):
    archive, night = small_night
    cat = read_table("star_catalog", archive.path("star_catalog", night=night)).to_pandas()
    assert cat.mag.max() <= 12.0
    plan = NightPlan(get_scenario("small"), 1, None)
    stars = plan.region_stars["SAO54449"]
    assert stars.mag.max() > 13.8
    counts = np.histogram(stars.mag, bins=[10, 11, 12, 13, 14])[0]
    ratios = counts[1:] / counts[:-1]
    assert np.all((ratios > 2.0) & (ratios < 3.3)), ratios


def test_truth_tables_cover_every_frame_and_pair(small_night):
    archive, night = small_night
    frames = read_table("truth_frames", archive.path("truth_frames", night=night)).to_pandas()
    objects = read_table("truth_objects", archive.path("truth_objects", night=night)).to_pandas()
    assert len(frames) == 20
    R = frames[[f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]].to_numpy().reshape(-1, 3, 3)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12)
    assert objects.pair_id.nunique() == 10
    assert objects.visible_left.all() and objects.visible_right.all()
    assert objects.range_left_km.between(20400, 20500).all()
    parallax = np.hypot(objects.left_xc - objects.right_xc, objects.left_yc - objects.right_yc)
    assert (parallax > 1).all()


def test_capture_log_lists_every_frame(small_night):
    archive, night = small_night
    log = read_table("capture_log", archive.path("capture_log", night=night,
                                                 station="marisel")).to_pandas()
    assert list(log.frame_id) == [f"marisel-{i:05d}" for i in range(10)]
    assert (log.event == "captured").all()


def _one_pair_with_right_station(tmp_path, **changes):
    """A one-pair small night whose right station is changed; returns (archive, sc, truth)."""
    sc = get_scenario("small")
    left, right = sc.stations
    sc = sc.with_(max_pairs=1, stations=(left, dataclasses.replace(right, **changes)))
    archive = Archive(tmp_path)
    simulate_night(archive, sc, seed=1, workers=1)
    frames = read_table("truth_frames", archive.path("truth_frames", night=sc.night)).to_pandas()
    return archive, sc, frames


def test_clock_offset_moves_the_true_mid_exposure_not_the_header(tmp_path):
    archive, sc, frames = _one_pair_with_right_station(tmp_path, clock_offset_s=0.25)
    dt = (frames.t_mid.iloc[1] - frames.t_mid.iloc[0]) / pd.Timedelta(seconds=1)
    assert dt == pytest.approx(0.25)
    h0 = read_raw_frame(archive.path("raw_frame", night=sc.night, station="feleacu",
                                     frame="feleacu-00000"))[1]
    h1 = read_raw_frame(archive.path("raw_frame", night=sc.night, station="marisel",
                                     frame="marisel-00000"))[1]
    assert h0.date_obs == h1.date_obs


def test_mirrored_camera_has_a_reflection_in_its_truth(tmp_path):
    _, _, frames = _one_pair_with_right_station(tmp_path, mirrored=True)
    R = frames[[f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]].to_numpy().reshape(-1, 3, 3)
    assert list(np.sign(np.linalg.det(R))) == [1.0, -1.0]
    assert list(frames.mirrored) == [False, True]


@pytest.mark.parametrize("orbit_class,range_km", [("MEO-GPS", 20400.0),
                                                   ("MEO-GLONASS", 19200.0),
                                                   ("HEO-MOLNIYA", 39800.0)])
def test_synthetic_element_set_passes_through_the_requested_point(paper_feleacu, orbit_class,
                                                                   range_km):
    from geometry import propagate_itrs, star_unit_vectors_itrs

    t = Time("2012-10-22T22:30:00", scale="utc")
    u = star_unit_vectors_itrs(16.9, 30.5, t, location=paper_feleacu.location)
    point = paper_feleacu.itrs_km + range_km * u
    tle = element_set_through(point, t, orbit_class, satnum=91000, name="TEST",
                              rng=np.random.default_rng(0))
    got = propagate_itrs([tle], t).position_km[0, 0]
    assert np.linalg.norm(got - point) < 0.2  # the TLE text rounds angles to 1e-4 deg


def test_builtin_paper_passes_are_the_papers_table_2(testdata):
    table = pd.read_csv(testdata / "paper_table2_observations.csv")
    passes = get_scenario("paper").passes
    assert len(passes) == len(table)
    for p, row in zip(passes, table.itertuples(), strict=True):
        assert (p.region, p.name, p.catalog_name) == (row.sky_region, row.satellite,
                                                      row.catalog_name)
        assert (p.start_utc, p.end_utc) == (row.start_utc, row.end_utc)
        assert p.range_km == pytest.approx(row.mean_predicted_range_km)
        assert (p.mid_ra_deg, p.mid_dec_deg) == pytest.approx((row.mid_ra_deg, row.mid_dec_deg))


def test_real_element_sets_cross_the_fields_of_table_2(testdata):
    plan = NightPlan(get_scenario("paper"), 0, testdata / "tle_2012-10-22_gnss_molniya.txt")
    table = pd.read_csv(testdata / "paper_table2_observations.csv")
    for (ra, dec), row in zip(plan.pass_centres, table.itertuples(), strict=True):
        assert abs(ra - row.mid_ra_deg) * np.cos(np.radians(dec)) < 0.05
        assert abs(dec - row.mid_dec_deg) < 0.05
    assert len(plan.tles) == 232


def test_simulate_command_refuses_to_overwrite_a_real_night(archive, capsys):
    assert main(["--archive", str(archive.root), "simulate", "2012-10-22", "--overwrite"]) == 2
    assert "not a simulated night" in capsys.readouterr().err


def test_simulate_command_writes_a_night(tmp_path, capsys):
    assert main(["--archive", str(tmp_path), "simulate", "n1", "--max-pairs", "1",
                 "--workers", "1", "--json"]) == 0
    assert '"pairs": 1' in capsys.readouterr().out
    assert Archive(tmp_path).nights() == ["n1"]


def test_pass_spec_is_a_plain_record():
    p = PassSpec("R1", "X", "X", "2012-10-22T00:00:00", "2012-10-22T00:01:00", 1.0, 2.0,
                 20000.0, "MEO-GPS")
    assert p.brightness_dnu == 40.0 and not p.flicker


def test_a_whole_night_span_has_a_frame_every_cadence_in_the_pass_nearest_in_time():
    """The bench's 3-hour night: 1,350 frames at 8 s, each pass inside its region's window."""
    sc = get_scenario("night3h")
    plan = NightPlan(sc, 11, None)
    starts = [t for _, t in plan.starts]
    steps = {round((b - a).to_value("s"), 6) for a, b in itertools.pairwise(starts)}
    assert len(starts) == 1350 and steps == {sc.cadence_s}
    for p in sc.passes:
        t0, t1 = Time(p.start_utc, scale="utc"), Time(p.end_utc, scale="utc")
        inside = [r for r, t in plan.starts
                  if t0 <= t and (t1 - t).to_value("s") >= sc.exptime_s]
        assert inside and set(inside) == {p.region}, p.name
    regions = [r for r, _, _ in plan.windows]
    assert len(regions) == len(set(regions))  # each field kept until the next pass nears
