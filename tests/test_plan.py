"""Planning a night (issue 20): windows, conditions, visits, night.toml, closing the loop.

The paper's night (Sec. 7, Table 2): its stations, the real element sets of that night, targets
GNSS and Molniya, 2012-10-22 21:30 to 24:00 UTC. Every window is checked against astropy's
AltAz (elevations, the Sun), the shadow against a case worked by hand.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import astropy.units as u
import numpy as np
import pandas as pd
import pytest
from astropy.coordinates import ITRS, AltAz, CartesianRepresentation, get_sun
from astropy.time import Time
from conftest import REPO, SHARED_TESTDATA

from geometry import Station, propagate_itrs, read_tles
from geometry.illumination import body_itrs_km, in_cylindrical_shadow, sunlit_fraction
from pipelines.plan import (
    Conditions,
    plan_night,
    plan_survey,
    select_targets,
    slew_time_s,
    star_counter,
)
from pipelines.simulate.scenario import FELEACU, MARISEL
from schemas import CameraSpec, NightManifest, RegionSpec, StationSpec

TLE = "tle_2012-10-22_gnss_molniya.txt"
START, END = Time("2012-10-22T21:30:00", scale="utc"), Time("2012-10-23T00:00:00", scale="utc")


def _stations(width=2352, height=1568, scale=1.0):
    return [StationSpec(s.id, s.lat_deg, s.lon_deg, s.height_m, s.side,
                        CameraSpec(width_px=width, height_px=height,
                                   focal_px=s.focal_px * scale)) for s in (FELEACU, MARISEL)]


@pytest.fixture(scope="module")
def paper_tles():
    if not (SHARED_TESTDATA / TLE).is_file():
        pytest.skip(f"{SHARED_TESTDATA} absent: the paper's element sets live outside the "
                    "repository")
    return select_targets(read_tles(SHARED_TESTDATA / TLE), ["GNSS", "MOLNIYA"])


@pytest.fixture(scope="module")
def paper_plan(paper_tles):
    sts = _stations()
    cond = Conditions()
    count, _ = star_counter(NightManifest("2012-10-22", tuple(sts)), None, cond)
    return plan_night(paper_tles, sts, START, END, cond, count), cond


# -- the shadow ---------------------------------------------------------------------------------

def test_the_shadow_at_geo_distance_matches_the_hand_computed_cone():
    """Behind the Earth at 42,164 km the umbra's radius is R_E - x (R_sun - R_E) / d_sun =
    6378 - 42164 * 689322 / 1.486e8 = 6182 km and the penumbra's R_E + x (R_sun + R_E) /
    d_sun = 6578 km (d_sun on 2012-10-22: 1.486e8 km); the cylinder's is R_E = 6378 km."""
    sun = body_itrs_km("sun", Time("2012-10-22T22:00:00", scale="utc"))[0]
    s_hat = sun / np.linalg.norm(sun)
    off = np.cross(s_hat, [0.0, 0.0, 1.0])
    off /= np.linalg.norm(off)
    at = {d: -42164.0 * s_hat + d * off for d in (0.0, 6150.0, 6300.0, 6450.0, 6620.0)}
    frac = {d: float(sunlit_fraction(p, sun)) for d, p in at.items()}
    assert frac[0.0] == 0.0 and frac[6150.0] == 0.0  # umbra
    assert 0.0 < frac[6300.0] < frac[6450.0] < 1.0  # penumbra, brighter outwards
    assert frac[6620.0] == 1.0
    assert in_cylindrical_shadow(at[6300.0], sun) and not in_cylindrical_shadow(at[6450.0], sun)
    assert float(sunlit_fraction(20000.0 * off, sun)) == 1.0  # beside the Earth


# -- the paper's night --------------------------------------------------------------------------

def test_the_papers_four_fields_give_the_papers_six_passes(paper_tles):
    """In the paper's fields (Table 2's sky regions), the windows found hold each of the six
    passes within 30 s of the paper's start and end (its planetarium program's), and the
    plan made in those fields alone catches at least six objects."""
    from pipelines.plan import compute_tracks, windows_in_field
    from pipelines.plan.night import field_centre

    table = pd.read_csv(SHARED_TESTDATA / "paper_table2_observations.csv")
    fields = [RegionSpec(region, float(g.mid_ra_deg.mean()), float(g.mid_dec_deg.mean()))
              for region, g in table.groupby("sky_region", sort=False)]
    sts = _stations()
    cond = Conditions()
    tracks = compute_tracks(paper_tles, sts, START, END, cond)
    found = {}
    for f in fields:
        centre = field_centre(tracks, f.ra_deg, f.dec_deg, len(tracks.t_s) // 2)
        for c in windows_in_field(tracks, centre, cond):
            found.setdefault((f.id, tracks.names[c.target]), []).append(
                (tracks.times[c.i0], tracks.times[c.i1]))
    for p in table.itertuples():
        (a, b), = found[p.sky_region, p.catalog_name]
        assert abs((a - Time(p.start_utc)).sec) <= 30, p.satellite
        assert abs((b - Time(p.end_utc)).sec) <= 30, p.satellite
    count, _ = star_counter(NightManifest("2012-10-22", tuple(sts)), None, cond)
    plan = plan_night(paper_tles, sts, START, END, cond, count, fields=tuple(fields))
    assert plan.windows.object_id.nunique() >= 6
    assert set(plan.windows.region) <= {f.id for f in fields}


def test_the_free_plan_catches_more_objects_for_longer_than_the_paper(paper_plan):
    plan, _ = paper_plan
    paper_s = 112 + 104 + 144 + 112 + 408 + 784  # Table 2's six windows
    assert plan.windows.object_id.nunique() >= 6
    assert plan.schedule.observed_s >= paper_s
    assert plan.schedule.score == max(s.score for s in plan.alternatives)
    assert {s.strategy for s in plan.alternatives} == {"earliest-end", "longest-first",
                                                      "fewest-options"}


def test_every_window_meets_the_conditions_by_astropys_altaz(paper_plan, paper_tles):
    """At the start, middle and end of every window: the object above 30 deg at both stations
    and the Sun below -12 deg (astropy AltAz, no refraction), the table's lowest elevation
    within 0.01 deg of astropy's, and the object sunlit."""
    plan, cond = paper_plan
    by_id = {str(t.satnum): t for t in paper_tles}
    w = plan.windows
    times, sats = [], []
    for r in w.itertuples():
        a, b = Time(r.start_utc, scale="utc"), Time(r.end_utc, scale="utc")
        times += [a, a + (b - a) / 2, b]
        sats += [r.object_id] * 3
    t = Time(times)
    pos = np.stack([propagate_itrs([by_id[s]], t[i]).position_km[0, 0]
                    for i, s in enumerate(sats)])
    sun = get_sun(t)
    for k, st in enumerate(_stations()):
        loc = Station(st.id, st.lat_deg, st.lon_deg, st.height_m).location
        frame = AltAz(obstime=t, location=loc, pressure=0)
        topo = pos - Station(st.id, st.lat_deg, st.lon_deg, st.height_m).itrs_km
        alt = ITRS(CartesianRepresentation(topo.T * u.km), obstime=t, location=loc
                   ).transform_to(frame).alt.deg
        assert alt.min() >= cond.min_elevation_deg - 0.01
        col = "elevation_left_deg" if k == 0 else "elevation_right_deg"
        lowest = alt.reshape(-1, 3).min(axis=1)
        assert np.all(w[col].to_numpy() <= lowest + 0.01)
        assert sun.transform_to(frame).alt.deg.max() <= cond.max_sun_elevation_deg
    assert (w.sunlit >= cond.min_sunlit).all()
    assert (w.duration_s >= cond.min_track_s).all()


def test_visits_leave_time_to_slew_and_settle(paper_plan):
    plan, cond = paper_plan
    step = plan.tracks.step_s
    for a, b in zip(plan.schedule.visits, plan.schedule.visits[1:], strict=False):
        assert (b.i0 - a.i1) * step >= slew_time_s(a.centre, b.centre, cond) - 1e-9


def test_every_visited_field_is_rich_enough_in_catalog_stars(paper_plan):
    plan, cond = paper_plan
    assert plan.stars and min(plan.stars.values()) >= cond.min_stars


# -- targets and survey -------------------------------------------------------------------------

def test_targets_are_classes_families_numbers_or_name_words(paper_tles):
    every = read_tles(SHARED_TESTDATA / TLE)
    assert len(select_targets(every, ["MOLNIYA"])) == 47
    assert {t.satnum for t in select_targets(every, ["24876"])} == {24876}
    assert all("GLONASS" in t.name or "NAVSTAR" in t.name
               for t in select_targets(every, ["GNSS"]))
    assert {t.satnum for t in select_targets(every, ["HEO"])} <= {t.satnum for t in every}
    with pytest.raises(ValueError, match="STARLINK"):
        select_targets(every, ["STARLINK"])


def test_a_geo_survey_visits_the_belt_above_both_elevation_limits(paper_tles):
    sts = _stations()
    cond = Conditions()
    count, _ = star_counter(NightManifest("2012-10-22", tuple(sts)), None, cond)
    plan, rows = plan_survey(paper_tles[:5], sts, START, START + 40 * u.min, cond, count,
                             kind="geo", dwell_s=300.0)
    assert len(plan.entries) >= 5
    # from 46.7 deg N the belt lies near declination -6.9 deg
    assert all(-8.0 < r.dec_deg < -6.0 for r in plan.regions)
    for e in plan.entries:
        assert (Time(e.end_utc) - Time(e.start_utc)).sec == pytest.approx(300.0)


# -- the command --------------------------------------------------------------------------------

def _station_file(path, st: StationSpec):
    path.write_text(f'id = "{st.id}"\nlat_deg = {st.lat_deg}\nlon_deg = {st.lon_deg}\n'
                    f'height_m = {st.height_m}\nside = "{st.side}"\n[camera]\n'
                    f"width_px = {st.camera.width_px}\nheight_px = {st.camera.height_px}\n"
                    f"focal_px = {st.camera.focal_px}\n")
    return path


def test_plan_help_lists_the_conditions():
    out = subprocess.run([sys.executable, "-m", "pipelines.cli", "plan", "--help"],
                         capture_output=True, text=True, cwd=REPO, check=True).stdout
    for flag in ("--tle", "--station", "--targets", "--from", "--to", "--min-elevation",
                 "--max-sun", "--min-moon", "--min-stars", "--survey", "--dwell"):
        assert flag in out


def test_plan_from_an_empty_folder_writes_night_toml_and_says_what_changed(paper_tles,
                                                                          tmp_path):
    from pipelines.cli import main
    from schemas import Archive

    files = [str(_station_file(tmp_path / f"{s.id}.toml", s)) for s in _stations()]
    argv = ["--archive", str(tmp_path / "archive"), "plan", "2012-10-22", "--tle",
            str(SHARED_TESTDATA / TLE), "--station", files[0], "--station", files[1],
            "--targets", "NAVSTAR", "--from", "22:20", "--to", "22:40", "--json"]
    assert main(argv) == 0
    archive = Archive(tmp_path / "archive")
    m = archive.manifest("2012-10-22")
    record = json.loads(archive.path("plan_record", night="2012-10-22").read_text())
    assert m.regions and m.schedule and m.tle_file == "tle.txt"
    assert record["changes"][0].startswith("new night 2012-10-22")
    assert [e["region"] for e in record["schedule"]] == [e.region for e in m.schedule]
    png = archive.path("plan_chart", night="2012-10-22", ext="png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(argv) == 0  # again: the same plan, nothing changed
    record = json.loads(archive.path("plan_record", night="2012-10-22").read_text())
    assert record["changes"] == ["nothing: night.toml already holds this plan"]


# -- closing the loop ---------------------------------------------------------------------------

def _loop(paper_tles, tmp_path, end: str, max_pairs: int | None):
    from pipelines.night import run_nights
    from pipelines.plan import sky_chart_png
    from pipelines.plan.rehearse import plan_scenario
    from pipelines.simulate import get_scenario, simulate_night
    from pipelines.simulate.elements import tle_text
    from schemas import Archive, read_table, write_artifact

    base = get_scenario("small")
    sts = _stations(base.width_px, base.height_px, base.focal_scale)
    cond = Conditions(edge_margin_px=25.0)
    count, _ = star_counter(NightManifest("2012-10-22", tuple(sts)), None, cond)
    gnss = select_targets(paper_tles, ["GNSS"])
    plan = plan_night(gnss, sts, Time("2012-10-22T22:20:00"), Time(end), cond, count)
    names = set(plan.windows.name)
    tle = tmp_path / "planned.txt"
    tle.write_text(tle_text([t for t in gnss if t.name.strip() in names]))
    scenario = plan_scenario(plan.windows, base).with_(max_pairs=max_pairs)
    archive = Archive(tmp_path / "archive")
    simulate_night(archive, scenario, tle_path=tle, workers=1)
    night = scenario.night
    write_artifact("plan_windows", plan.windows, archive.path("plan_windows", night=night))
    write_artifact("plan_chart", sky_chart_png(plan.tracks, plan.schedule, plan.region_ids,
                                               cond, "plan"),
                   archive.path("plan_chart", night=night, ext="png"))
    (report,) = run_nights(archive, [night])
    assert report.error is None
    seen = read_table("report_objects", archive.path("report_objects", night=night))
    page = archive.path("report_html", night=night).read_text()
    return plan.windows, seen.to_pandas(), page


def _detected_in_window(windows, seen, cadence_s):
    for w in windows.itertuples():
        row = seen[seen.name == w.name]
        assert len(row) == 1, w.name
        r = row.iloc[0]
        assert r.frames_detected >= 0.8 * r.frames_visible > 0
        start = pd.Timestamp(w.start_utc, tz="UTC")
        end = pd.Timestamp(w.end_utc, tz="UTC")
        assert start <= r.first_utc and r.last_utc <= end + pd.Timedelta(seconds=cadence_s)


def test_a_planned_window_simulated_and_run_is_detected_in_it(paper_tles, tmp_path):
    windows, seen, page = _loop(paper_tles, tmp_path, "2012-10-22T22:22:00", max_pairs=6)
    assert len(windows) == 1
    plan_section = page[page.index("Plan of the night"):]
    assert windows.name.iloc[0] in plan_section and "data:image/png;base64," in plan_section
    first = windows.iloc[:1]
    row = seen[seen.name == first.name.iloc[0]].iloc[0]
    assert row.frames_detected >= 5
    assert pd.Timestamp(first.start_utc.iloc[0], tz="UTC") <= row.first_utc


@pytest.mark.slow
def test_a_plan_simulated_and_run_detects_every_planned_object_in_its_window(paper_tles,
                                                                           tmp_path):
    windows, seen, _ = _loop(paper_tles, tmp_path, "2012-10-22T22:24:00", max_pairs=None)
    assert len(windows) >= 2
    _detected_in_window(windows, seen, 8.0)
    assert math.isfinite(seen.mean_measured_range_km.mean())
